//! 1 kHz path. `FixedVec<T, N>`: at most `N` `Copy` items in order, storage sized at compile time; a push
//! beyond the capacity is refused and counted. The CAN outbox every sans-IO `poll` fills is one of these
//! (`io::can::Outbox`), and so is the per-axis storage of an actuator implementation.

#[derive(Clone, Debug)]
pub struct FixedVec<T: Copy, const N: usize> {
    items: [T; N],
    len: usize,
    dropped: u64,
}

impl<T: Copy + Default, const N: usize> Default for FixedVec<T, N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<T: Copy + Default, const N: usize> FixedVec<T, N> {
    pub fn new() -> Self {
        Self::filled_with(T::default())
    }
}

impl<T: Copy, const N: usize> FixedVec<T, N> {
    /// Empty, with every slot initialised to `filler` (never visible).
    pub fn filled_with(filler: T) -> Self {
        Self {
            items: [filler; N],
            len: 0,
            dropped: 0,
        }
    }

    /// Appends `item`; when full the item is dropped, counted, and `false` returned.
    pub fn push(&mut self, item: T) -> bool {
        if self.len == N {
            self.dropped += 1;
            return false;
        }
        self.items[self.len] = item;
        self.len += 1;
        true
    }

    pub fn as_slice(&self) -> &[T] {
        &self.items[..self.len]
    }

    pub fn as_mut_slice(&mut self) -> &mut [T] {
        &mut self.items[..self.len]
    }

    pub fn get(&self, i: usize) -> Option<&T> {
        self.as_slice().get(i)
    }

    pub fn get_mut(&mut self, i: usize) -> Option<&mut T> {
        self.as_mut_slice().get_mut(i)
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub const fn capacity(&self) -> usize {
        N
    }

    pub fn clear(&mut self) {
        self.len = 0;
    }

    /// Items refused by a full vector since construction.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Removes the first `n` items (all of them if fewer), keeping the order of the rest.
    pub fn remove_front(&mut self, n: usize) {
        let n = n.min(self.len);
        self.items.copy_within(n..self.len, 0);
        self.len -= n;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_order_and_counts_overflow() {
        let mut o = FixedVec::<u8, 2>::new();
        assert!(o.push(1) && o.push(2));
        assert!(!o.push(3));
        assert_eq!(o.as_slice(), &[1, 2]);
        assert_eq!(o.dropped(), 1);
        o.remove_front(1);
        assert_eq!(o.as_slice(), &[2]);
        o.clear();
        assert!(o.is_empty());
    }
}
