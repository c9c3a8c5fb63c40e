//! 1 kHz path (the simulator's node and `SimBus`). A fixed-capacity FIFO for `Copy` items: storage sized at
//! compile time, no allocation, push fails when full.

/// Ring buffer of at most `N` items.
#[derive(Clone, Debug)]
pub struct Fifo<T: Copy, const N: usize> {
    items: [Option<T>; N],
    head: usize,
    len: usize,
}

impl<T: Copy, const N: usize> Default for Fifo<T, N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<T: Copy, const N: usize> Fifo<T, N> {
    pub fn new() -> Self {
        Self {
            items: [None; N],
            head: 0,
            len: 0,
        }
    }

    /// Appends `item`; gives it back when the queue is full.
    pub fn push(&mut self, item: T) -> Result<(), T> {
        if self.len == N {
            return Err(item);
        }
        self.items[(self.head + self.len) % N] = Some(item);
        self.len += 1;
        Ok(())
    }

    pub fn pop(&mut self) -> Option<T> {
        if self.len == 0 {
            return None;
        }
        let item = self.items[self.head].take();
        self.head = (self.head + 1) % N;
        self.len -= 1;
        item
    }

    pub fn peek(&self) -> Option<&T> {
        if self.len == 0 {
            return None;
        }
        self.items[self.head].as_ref()
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// Any sequence of pushes and pops behaves like an unbounded queue truncated at capacity.
        #[test]
        fn matches_a_bounded_model(ops in proptest::collection::vec(any::<Option<u8>>(), 0..200)) {
            let mut q: Fifo<u8, 5> = Fifo::new();
            let mut model = std::collections::VecDeque::new();
            for op in ops {
                match op {
                    Some(x) => {
                        let r = q.push(x);
                        if model.len() < 5 {
                            model.push_back(x);
                            prop_assert_eq!(r, Ok(()));
                        } else {
                            prop_assert_eq!(r, Err(x));
                        }
                    }
                    None => prop_assert_eq!(q.pop(), model.pop_front()),
                }
                prop_assert_eq!(q.len(), model.len());
                prop_assert_eq!(q.peek(), model.front());
            }
        }
    }
}
