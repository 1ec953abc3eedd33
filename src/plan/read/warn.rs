//! Import warnings, folded by kind so a drawing with 500 odd entities gives one
//! sentence, not 500.

use std::collections::HashMap;

/// Warnings in first-seen order, one per kind.
#[derive(Default)]
pub(super) struct Warnings {
    order: Vec<(String, usize)>,
    index: HashMap<String, usize>,
}

impl Warnings {
    /// Records `sentence` under `kind`; only the first sentence of a kind is kept.
    pub fn add(&mut self, kind: &str, sentence: String) {
        match self.index.get(kind) {
            Some(&i) => self.order[i].1 += 1,
            None => {
                self.index.insert(kind.to_string(), self.order.len());
                self.order.push((sentence, 1));
            }
        }
    }

    /// One sentence per kind, with a count of the others like it.
    pub fn into_sentences(self) -> Vec<String> {
        self.order
            .into_iter()
            .map(|(s, n)| match n {
                1 => s,
                _ => format!("{s} ({} more like it.)", n - 1),
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn folds_by_kind() {
        let mut w = Warnings::default();
        w.add("a", "First a.".into());
        w.add("b", "Only b.".into());
        w.add("a", "Second a.".into());
        assert_eq!(
            w.into_sentences(),
            vec![
                "First a. (1 more like it.)".to_string(),
                "Only b.".to_string()
            ]
        );
    }
}
