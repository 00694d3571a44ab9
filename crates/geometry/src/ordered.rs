//! Collecting into ordered maps and sets by insertion, and sorting through
//! one shared sort.
//!
//! `collect()` into a `BTreeMap` or `BTreeSet` (std's `FromIterator`)
//! buffers the items and sorts them with the stable slice sort before a
//! bulk build, which monomorphises one more copy of that sort (some 5 KB of
//! wasm) for every element type collected that way. Inserting one by one
//! (`Extend`) builds the same collection — equal keys keep the last value,
//! as `FromIterator` does — with code every map already has. The page and
//! its solver worker are downloaded, so the crates they link collect their
//! ordered collections through [`CollectByInsert`].

/// Sorts `v` by `cmp`, stably (equal elements keep their order, as
/// `slice::sort_by`), through one sort of `u32` indices with a dynamic
/// comparator that every caller shares: std's sorts are monomorphised per
/// element type and comparator, some 5 KB of wasm each.
pub fn sort_by<T>(v: &mut [T], cmp: impl Fn(&T, &T) -> std::cmp::Ordering) {
    let n = v.len();
    if n < 2 {
        return;
    }
    let mut order: Vec<u32> = (0..n as u32).collect();
    sort_indices(&mut order, &|a, b| cmp(&v[a as usize], &v[b as usize]));
    // v[k] ← v[order[k]], in place, cycle by cycle
    let mut done = vec![false; n];
    for i in 0..n {
        if done[i] {
            continue;
        }
        let mut j = i;
        loop {
            done[j] = true;
            let k = order[j] as usize;
            if k == i {
                break;
            }
            v.swap(j, k);
            j = k;
        }
    }
}

/// Sorts `v` by the key `key` returns, stably ([`sort_by`]).
pub fn sort_by_key<T, K: Ord>(v: &mut [T], key: impl Fn(&T) -> K) {
    sort_by(v, |a, b| key(a).cmp(&key(b)));
}

/// The one sort behind [`sort_by`]: ties are broken by index, which makes
/// the unstable sort's order the stable one.
#[inline(never)]
fn sort_indices(order: &mut [u32], cmp: &dyn Fn(u32, u32) -> std::cmp::Ordering) {
    order.sort_unstable_by(|&a, &b| cmp(a, b).then(a.cmp(&b)));
}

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

    use super::{sort_by, sort_by_key, CollectByInsert};

    #[test]
    fn sort_by_gives_the_stable_sorts_order() {
        // many short vectors with repeated keys, against std's stable sort
        let mut seed = 12345u64;
        let mut next = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            seed
        };
        for n in 0..200 {
            let v: Vec<(u64, usize)> = (0..n).map(|i| (next() % 7, i)).collect();
            let mut want = v.clone();
            want.sort_by(|a, b| b.0.cmp(&a.0));
            let mut got = v.clone();
            sort_by(&mut got, |a, b| b.0.cmp(&a.0));
            assert_eq!(got, want, "n = {n}");
            let mut got = v.clone();
            sort_by_key(&mut got, |x| x.0);
            want.sort_by_key(|x| x.0);
            assert_eq!(got, want, "n = {n}, by key");
        }
    }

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
