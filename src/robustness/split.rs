//! One outer split seen by every condition: the training and test frames of fold `k` per
//! condition, from folds dealt by item over the whole manifest, so that an item tested in
//! one condition is trained on in none.

use std::collections::BTreeMap;

/// The frames (indices into the frame list) of one split, per condition in the order of
/// the names given to [`condition_split`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ConditionSplit {
    /// Frames of each condition whose item is not in fold `k`, in frame order.
    pub train: Vec<Vec<usize>>,
    /// Frames of each condition whose item is in fold `k`, in frame order.
    pub test: Vec<Vec<usize>>,
}

/// Splits frames `i` (item `items[i]`, condition `conditions[i]`, fold `fold_of[i]`) at fold
/// `k` for each of `names`; frames of other conditions are left out.
///
/// Panics when an item is on both sides, in the same or in different conditions: folds
/// dealt per condition could put a garment's Xtion frames in training and its stereo frames
/// in the test, and every cross-condition number would then be a leak.
///
/// ```
/// use clothsort::robustness::condition_split;
/// let items = ["a", "a", "b", "b"].map(String::from);
/// let conditions = ["x", "y", "x", "y"].map(String::from);
/// let names = ["x", "y"].map(String::from);
/// let s = condition_split(&items, &conditions, &[0, 0, 1, 1], 0, &names);
/// assert_eq!((s.train, s.test), (vec![vec![2], vec![3]], vec![vec![0], vec![1]]));
/// ```
pub fn condition_split(
    items: &[String],
    conditions: &[String],
    fold_of: &[usize],
    k: usize,
    names: &[String],
) -> ConditionSplit {
    assert!(items.len() == conditions.len() && items.len() == fold_of.len(), "one entry a frame");
    let mut train = vec![Vec::new(); names.len()];
    let mut test = vec![Vec::new(); names.len()];
    // Where each item was tested and trained on, to name the first leak.
    let mut tested: BTreeMap<&str, &str> = BTreeMap::new();
    let mut trained: BTreeMap<&str, &str> = BTreeMap::new();
    for (f, condition) in conditions.iter().enumerate() {
        let Some(c) = names.iter().position(|n| n == condition) else { continue };
        if fold_of[f] == k {
            test[c].push(f);
            tested.entry(&items[f]).or_insert(condition);
        } else {
            train[c].push(f);
            trained.entry(&items[f]).or_insert(condition);
        }
    }
    for (item, test_condition) in &tested {
        if let Some(train_condition) = trained.get(item) {
            panic!(
                "fold {k}: a test item is also in the training set (item `{item}` tested on \
                 {test_condition}, trained on {train_condition})"
            );
        }
    }
    ConditionSplit { train, test }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_condition_gets_its_frames_and_others_are_left_out() {
        let items = ["a", "a", "a", "b", "b", "c"].map(String::from);
        let conditions = ["x", "y", "z", "x", "y", "x"].map(String::from);
        let names = ["y", "x"].map(String::from);
        let s = condition_split(&items, &conditions, &[0, 0, 0, 1, 1, 1], 1, &names);
        assert_eq!(s.test, vec![vec![4], vec![3, 5]]);
        assert_eq!(s.train, vec![vec![1], vec![0]]);
    }

    #[test]
    #[should_panic(expected = "item `a` tested on y, trained on x")]
    fn folds_dealt_per_condition_are_caught() {
        // Item a is in fold 0 for condition y but in fold 1 for condition x: training on x
        // at k = 0 would see it, and testing on y would score it.
        let items = ["a", "a", "b", "b"].map(String::from);
        let conditions = ["x", "y", "x", "y"].map(String::from);
        let names = ["x", "y"].map(String::from);
        condition_split(&items, &conditions, &[1, 0, 0, 1], 0, &names);
    }
}
