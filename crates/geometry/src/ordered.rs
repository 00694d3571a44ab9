//! Collecting into ordered maps and sets by insertion.
//!
//! `collect()` into a `BTreeMap` or `BTreeSet` (std's `FromIterator`)
//! buffers the items and sorts them with the stable slice sort before a
//! bulk build, which monomorphises one more copy of that sort (some 5 KB of
//! wasm) for every element type collected that way. Inserting one by one
//! (`Extend`) builds the same collection — equal keys keep the last value,
//! as `FromIterator` does — with code every map already has. The page and
//! its solver worker are downloaded, so the crates they link collect their
//! ordered collections through [`CollectByInsert`].

/// `collect` for collections built by [`Extend`] (module docs).
pub trait CollectByInsert: Iterator + Sized {
    /// The collection `C` with every item inserted in turn.
    fn collect_by_insert<C: Default + Extend<Self::Item>>(self) -> C {
        let mut c = C::default();
        c.extend(self);
        c
    }
}

impl<I: Iterator> CollectByInsert for I {}

#[cfg(test)]
mod tests {
    use std::collections::{BTreeMap, BTreeSet};

    use super::CollectByInsert;

    #[test]
    fn it_builds_what_collect_builds_and_equal_keys_keep_the_last_value() {
        let items = [(3, 'a'), (1, 'b'), (3, 'c'), (2, 'd'), (1, 'e')];
        let want: BTreeMap<i32, char> = items.iter().copied().collect();
        let got: BTreeMap<i32, char> = items.iter().copied().collect_by_insert();
        assert_eq!(got, want);
        assert_eq!(got[&3], 'c');
        let set: BTreeSet<i32> = [5, 1, 5, 3].into_iter().collect_by_insert();
        assert_eq!(set.into_iter().collect::<Vec<_>>(), vec![1, 3, 5]);
    }
}
