//! Work buffers that a hot update keeps between calls so as not to allocate.

use std::ops::{Deref, DerefMut};

/// Buffers `T` kept between calls, not part of their owner's state: a clone starts empty
/// (`T::default()`) and any two compare equal, so the owner's derived `Clone` and `PartialEq`
/// see its state only (a checkpoint carries no buffers; two filters in the same state are
/// equal whatever their buffers hold).
#[derive(Debug, Default)]
pub struct Work<T>(pub T);

impl<T: Default> Clone for Work<T> {
    fn clone(&self) -> Self {
        Self::default()
    }
}

impl<T> PartialEq for Work<T> {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

impl<T> Deref for Work<T> {
    type Target = T;
    fn deref(&self) -> &T {
        &self.0
    }
}

impl<T> DerefMut for Work<T> {
    fn deref_mut(&mut self) -> &mut T {
        &mut self.0
    }
}
