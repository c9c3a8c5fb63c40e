//! 1 kHz path. The process's real-time OS calls, below both `rt` and `io` (which both need monotonic time):
//! memory locking, a prefaulted stack, SCHED_FIFO, CPU affinity, the absolute-time sleep on CLOCK_MONOTONIC
//! and the thread's page-fault counter.

use nix::sched::{CpuSet, sched_setaffinity};
use nix::sys::mman::{MlockAllFlags, mlockall};
use nix::sys::resource::{UsageWho, getrusage};
use nix::unistd::Pid;

/// Bytes of stack touched before the loop starts, so the loop never faults a stack page in.
pub const PREFAULT_STACK_BYTES: usize = 256 * 1024;
/// Stack size of the loop thread (larger than the prefaulted part).
pub const LOOP_STACK_BYTES: usize = 1024 * 1024;

/// One real-time setting the process could not get.
#[derive(Debug, thiserror::Error)]
pub enum RtError {
    #[error(
        "mlockall(MCL_CURRENT|MCL_FUTURE) failed: {0} (needs CAP_IPC_LOCK or LimitMEMLOCK=infinity)"
    )]
    Lock(nix::Error),
    #[error("SCHED_FIFO priority {priority} refused: {source} (needs CAP_SYS_NICE or LimitRTPRIO)")]
    Fifo { priority: i32, source: nix::Error },
    #[error("pinning to CPU {cpu} failed: {source}")]
    Affinity { cpu: usize, source: nix::Error },
    #[error(
        "holding /dev/cpu_dma_latency at 0 failed: {0} (deep CPU idle states add wake-up latency)"
    )]
    DmaLatency(std::io::Error),
}

/// Kept open for the life of the process: the kernel honours the request only while the file is open.
static DMA_LATENCY: std::sync::OnceLock<std::fs::File> = std::sync::OnceLock::new();

/// Ask the kernel's PM QoS for a zero CPU wake-up latency (no deep idle states), as cyclictest does.
fn hold_zero_dma_latency() -> std::io::Result<()> {
    use std::io::Write;
    if DMA_LATENCY.get().is_some() {
        return Ok(());
    }
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/cpu_dma_latency")?;
    f.write_all(&0i32.to_ne_bytes())?;
    let _ = DMA_LATENCY.set(f);
    Ok(())
}

/// What `make_realtime` obtained; each refusal is kept so the caller can warn or stop (`--require-rt`).
#[derive(Debug, Default)]
pub struct RtOutcome {
    pub refused: Vec<RtError>,
}

impl RtOutcome {
    pub fn is_full(&self) -> bool {
        self.refused.is_empty()
    }
}

/// Make the calling thread a real-time thread. Call on the loop thread, before the first cycle.
pub fn make_realtime(priority: i32, cpu: Option<usize>) -> RtOutcome {
    let mut refused = Vec::new();
    if let Err(e) = mlockall(MlockAllFlags::MCL_CURRENT | MlockAllFlags::MCL_FUTURE) {
        refused.push(RtError::Lock(e));
    }
    prefault_stack();
    if let Some(cpu) = cpu {
        let mut set = CpuSet::new();
        let pinned = set
            .set(cpu)
            .and_then(|_| sched_setaffinity(Pid::from_raw(0), &set));
        if let Err(source) = pinned {
            refused.push(RtError::Affinity { cpu, source });
        }
    }
    if let Err(source) = set_fifo(priority) {
        refused.push(RtError::Fifo { priority, source });
    }
    if let Err(e) = hold_zero_dma_latency() {
        refused.push(RtError::DmaLatency(e));
    }
    RtOutcome { refused }
}

fn set_fifo(priority: i32) -> nix::Result<()> {
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: pthread_self() is the calling thread; param is a valid sched_param for the call's duration.
    let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
    if rc == 0 {
        Ok(())
    } else {
        Err(nix::Error::from_raw(rc))
    }
}

#[inline(never)]
fn prefault_stack() {
    let mut buf = [0u8; PREFAULT_STACK_BYTES];
    for page in buf.chunks_mut(4096) {
        page[0] = 1;
    }
    std::hint::black_box(&mut buf);
}

/// CLOCK_MONOTONIC now, in ns.
pub fn now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: ts is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// CLOCK_REALTIME now, in ns: the clock of SocketCAN's kernel receive timestamps.
pub fn realtime_now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: ts is a valid, writable timespec; CLOCK_REALTIME always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_REALTIME, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleep until the absolute CLOCK_MONOTONIC time `deadline_ns` (TIMER_ABSTIME: no drift, no accumulated error).
pub fn sleep_until_ns(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: ts is a valid timespec; the remainder pointer may be null with TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        if rc != libc::EINTR {
            return;
        }
    }
}

/// Minor page faults of the calling thread so far.
pub fn thread_minor_faults() -> u64 {
    getrusage(UsageWho::RUSAGE_THREAD)
        .map(|u| u.minor_page_faults() as u64)
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn absolute_sleep_reaches_its_deadline() {
        let start = now_ns();
        let deadline = start + 2_000_000;
        sleep_until_ns(deadline);
        assert!(now_ns() >= deadline);
        // A deadline in the past returns at once rather than sleeping a period.
        sleep_until_ns(start);
    }

    #[test]
    fn realtime_setup_reports_what_it_could_not_get() {
        let out = std::thread::spawn(|| make_realtime(1, Some(0)))
            .join()
            .expect("thread");
        // Either everything worked or each refusal names its setting.
        for e in &out.refused {
            let text = e.to_string();
            assert!(
                text.contains("mlockall")
                    || text.contains("SCHED_FIFO")
                    || text.contains("CPU 0")
                    || text.contains("cpu_dma_latency"),
                "{text}"
            );
        }
        let bad_cpu = std::thread::spawn(|| make_realtime(1, Some(4000)))
            .join()
            .expect("thread");
        assert!(
            bad_cpu
                .refused
                .iter()
                .any(|e| matches!(e, RtError::Affinity { cpu: 4000, .. }))
        );
    }

    #[test]
    fn fault_counter_counts_touched_pages() {
        const PAGE: usize = 4096;
        let mut v = vec![0u8; 65 * PAGE];
        // Another test thread may have called mlockall(MCL_FUTURE), which populates new memory up front
        // (faults not counted to the thread): unlock and drop whole pages so that the touches below fault.
        let skip = v.as_ptr().align_offset(PAGE);
        let pages = &mut v[skip..skip + 64 * PAGE];
        // SAFETY: the range is inside `v`, page-aligned, and holds plain bytes that may read back as zero.
        unsafe {
            libc::munlock(pages.as_ptr().cast(), pages.len());
            libc::madvise(pages.as_mut_ptr().cast(), pages.len(), libc::MADV_DONTNEED);
        }
        let before = thread_minor_faults();
        for p in pages.chunks_mut(PAGE) {
            p[0] = 1;
        }
        std::hint::black_box(&v);
        assert!(thread_minor_faults() > before);
    }
}
