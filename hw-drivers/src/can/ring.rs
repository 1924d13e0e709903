//! A fixed-capacity FIFO ring: storage allocated once at construction, never again.

/// FIFO of `Copy` values with a capacity fixed at construction. `push`/`pop` never allocate.
#[derive(Debug)]
pub(crate) struct Ring<T> {
    /// Slot storage; `len` slots starting at `head` (wrapping) are occupied.
    buf: Box<[T]>,
    /// Index of the oldest element.
    head: usize,
    /// Number of occupied slots, `<= buf.len()`.
    len: usize,
}

impl<T: Copy + Default> Ring<T> {
    /// A ring holding at most `capacity` (>= 1) values.
    #[cfg_attr(not(feature = "sim"), allow(dead_code))] // the simulated wires' use
    pub(crate) fn new(capacity: usize) -> Self {
        Self::filled(capacity, T::default())
    }
}

impl<T: Copy> Ring<T> {
    /// A ring holding at most `capacity` (>= 1) values; `fill` initialises the unused slots.
    pub(crate) fn filled(capacity: usize, fill: T) -> Self {
        Self {
            buf: vec![fill; capacity.max(1)].into_boxed_slice(),
            head: 0,
            len: 0,
        }
    }

    /// Appends `value`, or hands it back when full.
    pub(crate) fn push(&mut self, value: T) -> Result<(), T> {
        if self.len == self.buf.len() {
            return Err(value);
        }
        let idx = (self.head + self.len) % self.buf.len();
        self.buf[idx] = value;
        self.len += 1;
        Ok(())
    }

    /// Removes and returns the oldest value.
    pub(crate) fn pop(&mut self) -> Option<T> {
        if self.len == 0 {
            return None;
        }
        let v = self.buf[self.head];
        self.head = (self.head + 1) % self.buf.len();
        self.len -= 1;
        Some(v)
    }

    /// The oldest value.
    #[cfg_attr(not(feature = "sim"), allow(dead_code))] // the simulated wires' use
    pub(crate) fn peek(&self) -> Option<&T> {
        if self.len == 0 {
            None
        } else {
            Some(&self.buf[self.head])
        }
    }

    /// Number of values held.
    #[cfg_attr(not(feature = "sim"), allow(dead_code))] // the simulated wires' use
    pub(crate) fn len(&self) -> usize {
        self.len
    }

    /// Maximum number of values.
    #[cfg_attr(not(feature = "sim"), allow(dead_code))] // the simulated wires' use
    pub(crate) fn capacity(&self) -> usize {
        self.buf.len()
    }

    /// Drops every value (in place).
    #[cfg_attr(not(feature = "sim"), allow(dead_code))] // the simulated wires' use
    pub(crate) fn clear(&mut self) {
        self.head = 0;
        self.len = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::Ring;

    #[test]
    fn fifo_wraps_and_refuses_when_full() {
        let mut r = Ring::<u32>::new(3);
        assert_eq!(r.capacity(), 3);
        for round in 0..5 {
            assert!(r.push(round * 10).is_ok());
            assert!(r.push(round * 10 + 1).is_ok());
            assert!(r.push(round * 10 + 2).is_ok());
            assert_eq!(r.push(99), Err(99));
            assert_eq!(r.peek(), Some(&(round * 10)));
            assert_eq!(r.pop(), Some(round * 10));
            assert_eq!(r.pop(), Some(round * 10 + 1));
            assert_eq!(r.len(), 1);
            assert_eq!(r.pop(), Some(round * 10 + 2));
            assert_eq!(r.pop(), None);
        }
        r.push(1).unwrap();
        r.clear();
        assert_eq!(r.pop(), None);
    }
}
