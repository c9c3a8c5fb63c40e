//! 1 kHz path. A sequence counter: one writer (the loop) publishes several atomics as one, readers retry
//! until no write overlapped their read. The writer never waits and allocates nothing; the data it guards
//! are atomics the caller owns (plain relaxed stores and loads inside `write` / `read`).

use std::sync::atomic::{
    AtomicU64,
    Ordering::{Acquire, Relaxed, Release},
    fence,
};

/// Odd while a write is under way; 0 until the first write.
#[derive(Debug, Default)]
pub struct SeqCount(AtomicU64);

impl SeqCount {
    /// Publish what `f` stores as one (single writer only).
    pub fn write(&self, f: impl FnOnce()) {
        let s = self.0.load(Relaxed);
        self.0.store(s | 1, Relaxed);
        fence(Release);
        f();
        self.0.store((s | 1) + 1, Release);
    }

    /// Whether anything was ever written.
    pub fn written(&self) -> bool {
        self.0.load(Acquire) != 0
    }

    /// One try: `f`'s loads, or `None` when a write overlapped them.
    pub fn try_read<T>(&self, f: impl FnOnce() -> T) -> Option<T> {
        let before = self.0.load(Acquire);
        let v = f();
        fence(Acquire);
        (before & 1 == 0 && self.0.load(Relaxed) == before).then_some(v)
    }

    /// `f` again until no write overlapped it, at most `tries` times; then the last read, torn or not (a
    /// writer stalled inside its write must not hang a reader).
    pub fn read_bounded<T>(&self, tries: usize, mut f: impl FnMut() -> T) -> T {
        for _ in 1..tries {
            if let Some(v) = self.try_read(&mut f) {
                return v;
            }
            std::hint::spin_loop();
        }
        f()
    }

    /// `f` again until no write overlapped it (the writer never stays inside a write for long).
    pub fn read<T>(&self, mut f: impl FnMut() -> T) -> T {
        loop {
            if let Some(v) = self.try_read(&mut f) {
                return v;
            }
            std::hint::spin_loop();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;
    use std::sync::atomic::AtomicU64;

    #[test]
    fn a_read_overlapped_by_a_write_is_retried_never_taken() {
        let seq = SeqCount::default();
        assert!(!seq.written());
        // A read during which a write happens (the write runs inside the read closure).
        let torn = seq.try_read(|| seq.write(|| {}));
        assert_eq!(torn, None);
        assert!(seq.written());
        assert_eq!(seq.try_read(|| 7), Some(7));
    }

    #[test]
    fn readers_never_see_half_of_a_write() {
        let seq = Arc::new(SeqCount::default());
        let pair = Arc::new([AtomicU64::new(0), AtomicU64::new(0)]);
        let (s, p) = (seq.clone(), pair.clone());
        let writer = std::thread::spawn(move || {
            for i in 1..=200_000u64 {
                s.write(|| {
                    p[0].store(i, Relaxed);
                    p[1].store(i, Relaxed);
                });
            }
        });
        let mut reads = 0u64;
        while !writer.is_finished() || reads == 0 {
            let (a, b) = seq.read(|| (pair[0].load(Relaxed), pair[1].load(Relaxed)));
            assert_eq!(a, b, "a torn read");
            reads += 1;
        }
        writer.join().expect("writer");
    }
}
