//! Cross-validation folds: by item (every frame of a garment in the same fold, the same
//! number of items of each class per fold) or by row, both stratified and seeded.

use crate::error::{Error, Result};
use kernels_ref::rng::SplitMix64;
use std::collections::{BTreeMap, BTreeSet};

/// Fisher-Yates shuffle with a seeded generator.
fn shuffle<T>(v: &mut [T], rng: &mut SplitMix64) {
    for i in (1..v.len()).rev() {
        v.swap(i, rng.below(i + 1));
    }
}

/// The fold of every row, splitting by item: each class's items are shuffled and dealt to
/// the folds in turn (starting where the previous class stopped, so fold sizes stay even when
/// item counts do not divide).
///
/// ```
/// use clothsort::eval::folds::item_folds;
/// let items = ["a1", "a1", "a2", "b1", "b2", "b2"].map(String::from);
/// let folds = item_folds(&items, &[0, 0, 0, 1, 1, 1], 2, 7).unwrap();
/// assert_eq!(folds[0], folds[1]); // frames of one item stay together
/// assert_ne!(folds[0], folds[2]); // the two items of a class go to different folds
/// ```
pub fn item_folds(
    items: &[String],
    labels: &[usize],
    n_folds: usize,
    seed: u64,
) -> Result<Vec<usize>> {
    check_folds(n_folds)?;
    let mut by_class: BTreeMap<usize, BTreeSet<&str>> = BTreeMap::new();
    for (item, &label) in items.iter().zip(labels) {
        by_class.entry(label).or_default().insert(item);
    }
    let mut rng = SplitMix64::new(seed);
    let mut fold_of: BTreeMap<&str, usize> = BTreeMap::new();
    let mut next = 0;
    for (class, set) in &by_class {
        if set.len() < n_folds {
            return Err(Error::parameter(format!(
                "`folds` {n_folds}: class {class} has only {} items (folds split by item)",
                set.len()
            )));
        }
        let mut list: Vec<&str> = set.iter().copied().collect();
        shuffle(&mut list, &mut rng);
        for item in list {
            if fold_of.insert(item, next % n_folds).is_some() {
                return Err(Error::input(format!("item `{item}` appears in two categories")));
            }
            next += 1;
        }
    }
    Ok(items.iter().map(|i| fold_of[i.as_str()]).collect())
}

/// The fold of every row, stratified by class: each class's rows shuffled and dealt in turn.
pub fn row_folds(labels: &[usize], n_folds: usize, seed: u64) -> Result<Vec<usize>> {
    check_folds(n_folds)?;
    let mut rng = SplitMix64::new(seed);
    let mut by_class: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
    for (row, &label) in labels.iter().enumerate() {
        by_class.entry(label).or_default().push(row);
    }
    let mut folds = vec![0; labels.len()];
    let mut next = 0;
    for rows in by_class.values_mut() {
        shuffle(rows, &mut rng);
        for &row in rows.iter() {
            folds[row] = next % n_folds;
            next += 1;
        }
    }
    Ok(folds)
}

fn check_folds(n_folds: usize) -> Result<()> {
    if n_folds < 2 {
        return Err(Error::parameter(format!("`folds` {n_folds} must be at least 2")));
    }
    Ok(())
}

/// Training and test rows of fold `k`; panics if an item is on both sides, since every
/// number computed afterwards would be a leak.
pub fn split(folds: &[usize], k: usize, items: Option<&[String]>) -> (Vec<usize>, Vec<usize>) {
    let (test, train): (Vec<usize>, Vec<usize>) = (0..folds.len()).partition(|&r| folds[r] == k);
    if let Some(items) = items {
        let test_items: BTreeSet<&str> = test.iter().map(|&r| items[r].as_str()).collect();
        assert!(
            train.iter().all(|&r| !test_items.contains(items[r].as_str())),
            "fold {k}: a test item is also in the training set"
        );
    }
    (train, test)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn item_folds_balance_classes_and_never_split_an_item() {
        // 5 classes x 10 items x 3 frames, 5 folds: 2 items of each class per fold.
        let (mut items, mut labels) = (Vec::new(), Vec::new());
        for c in 0..5 {
            for i in 0..10 {
                for _ in 0..3 {
                    items.push(format!("c{c}-i{i}"));
                    labels.push(c);
                }
            }
        }
        let folds = item_folds(&items, &labels, 5, 3).unwrap();
        for k in 0..5 {
            for c in 0..5 {
                let in_fold: BTreeSet<&String> = (0..items.len())
                    .filter(|&r| folds[r] == k && labels[r] == c)
                    .map(|r| &items[r])
                    .collect();
                assert_eq!(in_fold.len(), 2, "fold {k} class {c}");
            }
            let (train, test) = split(&folds, k, Some(&items));
            assert_eq!(train.len() + test.len(), items.len());
            assert_eq!(test.len(), 5 * 2 * 3);
        }
        assert_ne!(folds, item_folds(&items, &labels, 5, 4).unwrap(), "the seed matters");
        assert!(item_folds(&items, &labels, 11, 0).is_err());
        assert!(item_folds(&items, &labels, 1, 0).is_err());
    }

    #[test]
    #[should_panic(expected = "a test item is also in the training set")]
    fn a_leaking_split_is_caught() {
        let items = ["a", "a", "b", "b"].map(String::from);
        split(&[0, 1, 0, 1], 0, Some(&items));
    }

    #[test]
    fn row_folds_are_stratified() {
        let labels: Vec<usize> = (0..30).map(|i| i % 3).collect();
        let folds = row_folds(&labels, 5, 1).unwrap();
        for k in 0..5 {
            for c in 0..3 {
                let n = (0..30).filter(|&r| folds[r] == k && labels[r] == c).count();
                assert_eq!(n, 2);
            }
        }
    }
}
