//! A pure function's value remembered for its last input.

/// A pure function's value remembered for its last input (`K`, the input's bits): the same
/// value, computed once per input.
#[derive(Debug, Clone)]
pub(crate) struct Last<K: Copy, V: Copy>(std::cell::Cell<Option<(K, V)>>);

impl<K: Copy, V: Copy> Default for Last<K, V> {
    fn default() -> Self {
        Self(std::cell::Cell::new(None))
    }
}

impl<K: Copy + PartialEq, V: Copy> Last<K, V> {
    /// The value for `key`: the remembered one when `key` is the last, else `f()` (remembered).
    pub(crate) fn get_or(&self, key: K, f: impl FnOnce() -> V) -> V {
        match self.0.get() {
            Some((k, v)) if k == key => v,
            _ => {
                let v = f();
                self.0.set(Some((key, v)));
                v
            }
        }
    }
}
