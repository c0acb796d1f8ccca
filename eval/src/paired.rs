//! Paired comparison of two trackers on the same sequences: per metric, the mean over sequences
//! of each tracker's score, the mean per-sequence difference with its standard error, and how
//! many sequences got better or worse.
//!
//! Why paired: sequences differ from each other far more than two trackers differ on one
//! sequence, so the per-sequence difference has a much smaller spread than either tracker's
//! scores, and its standard error tells whether a gap between two COMBINED scores is more than
//! the noise of the sequences that happened to be drawn.

use crate::error::{EvalError, Result};
use crate::report::{Evaluation, Summary, columns};

/// Differences smaller than this (in fractions) are float rounding: the sequence is unchanged.
const UNCHANGED: f64 = 1e-12;

/// A metric compared per sequence.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Metric {
    /// Its name, as in the `eval --json` keys.
    pub name: &'static str,
    /// Reads it from a summary.
    pub value: fn(&Summary) -> f64,
    /// Whether a larger value is better (OSPA is a distance: lower is better).
    pub higher_is_better: bool,
    /// Whether it is a fraction, shown as a percentage (OSPA is a distance, shown as it is).
    pub percent: bool,
}

impl Metric {
    /// A fraction for which a larger value is better.
    const fn higher(name: &'static str, value: fn(&Summary) -> f64) -> Self {
        Self {
            name,
            value,
            higher_is_better: true,
            percent: true,
        }
    }
}

/// The metrics of the comparison: the headline scores of the README tables.
pub(crate) const METRICS: [Metric; 6] = [
    Metric::higher("HOTA", |s| s.hota),
    Metric::higher("DetA", |s| s.det_a),
    Metric::higher("AssA", |s| s.ass_a),
    Metric::higher("IDF1", |s| s.idf1),
    Metric::higher("MOTA", |s| s.mota),
    Metric {
        name: "OSPA",
        value: |s| s.ospa,
        higher_is_better: false,
        percent: false,
    },
];

/// Paired statistics of one metric over the sequences.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct PairedStat {
    /// Mean over the sequences of the compared tracker's score.
    pub mean_pred: f64,
    /// Mean over the sequences of the baseline's score.
    pub mean_baseline: f64,
    /// Mean of `pred − baseline` per sequence.
    pub mean_diff: f64,
    /// Standard error of `mean_diff`: the sample standard deviation of the differences over
    /// √n; `None` for a single sequence, where it is undefined.
    pub std_error: Option<f64>,
    /// Sequences on which the compared tracker is better.
    pub better: usize,
    /// Sequences on which it is worse.
    pub worse: usize,
}

impl PairedStat {
    /// The statistics of `(pred, baseline)` pairs, one per sequence; `None` for no pairs.
    pub(crate) fn from_pairs(pairs: &[(f64, f64)], higher_is_better: bool) -> Option<Self> {
        if pairs.is_empty() {
            return None;
        }
        let n = pairs.len() as f64;
        let diffs: Vec<f64> = pairs.iter().map(|(p, b)| p - b).collect();
        let mean_diff = diffs.iter().sum::<f64>() / n;
        let std_error = (pairs.len() > 1).then(|| {
            let var = diffs.iter().map(|d| (d - mean_diff).powi(2)).sum::<f64>() / (n - 1.0);
            (var / n).sqrt()
        });
        let sign = if higher_is_better { 1.0 } else { -1.0 };
        let count = |keep: fn(f64) -> bool| {
            diffs
                .iter()
                .filter(|d| d.abs() > UNCHANGED && keep(sign * **d))
                .count()
        };
        Some(Self {
            mean_pred: pairs.iter().map(|p| p.0).sum::<f64>() / n,
            mean_baseline: pairs.iter().map(|p| p.1).sum::<f64>() / n,
            mean_diff,
            std_error,
            better: count(|d| d > 0.0),
            worse: count(|d| d < 0.0),
        })
    }
}

/// Two evaluations on the same sequences, compared per sequence.
#[derive(Debug, Clone)]
pub struct PairedComparison {
    /// Number of sequences compared.
    pub sequences: usize,
    /// The COMBINED summaries of the compared tracker and the baseline.
    pub combined: (Summary, Summary),
    /// One row per metric of [`METRICS`].
    pub(crate) rows: Vec<(Metric, PairedStat)>,
}

impl PairedComparison {
    /// Pairs the sequences of `pred` and `baseline` by name. Both must hold the same sequences
    /// (as two evaluations against one ground truth do), and at least one.
    pub fn new(pred: &Evaluation, baseline: &Evaluation) -> Result<Self> {
        let mut pairs = Vec::with_capacity(pred.sequences.len());
        for (name, p) in &pred.sequences {
            let b = baseline
                .sequences
                .iter()
                .find(|(n, _)| n == name)
                .ok_or_else(|| EvalError::Compare(format!("the baseline lacks sequence {name}")))?;
            pairs.push((p.summary(), b.1.summary()));
        }
        if pairs.len() != baseline.sequences.len() {
            return Err(EvalError::Compare(
                "the baseline has sequences the compared results lack".into(),
            ));
        }
        let rows = METRICS
            .iter()
            .map(|m| {
                let values: Vec<(f64, f64)> = pairs
                    .iter()
                    .map(|(p, b)| ((m.value)(p), (m.value)(b)))
                    .collect();
                PairedStat::from_pairs(&values, m.higher_is_better)
                    .map(|s| (*m, s))
                    .ok_or_else(|| EvalError::Compare("no sequences to compare".into()))
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            sequences: pairs.len(),
            combined: (pred.combined.summary(), baseline.combined.summary()),
            rows,
        })
    }

    /// The text block: per metric, COMBINED and per-sequence means of both, the mean
    /// difference ± its standard error, and the sequences better and worse. Fractions are shown
    /// as percentages, OSPA as it is.
    pub fn table(&self) -> String {
        let mut out = format!(
            "Paired per sequence: --pred minus --baseline over {} sequences \
             (mean ± standard error; OSPA: lower is better)\n",
            self.sequences
        );
        let heads = [
            "metric",
            "COMBINED pred",
            "COMBINED base",
            "mean pred",
            "mean base",
            "difference",
            "better",
            "worse",
        ];
        let rows: Vec<Vec<String>> = std::iter::once(heads.map(String::from).to_vec())
            .chain(self.rows.iter().map(|r| self.cells(r).to_vec()))
            .collect();
        out.push_str(&columns(&rows, 0));
        out
    }

    fn cells(&self, (m, s): &(Metric, PairedStat)) -> [String; 8] {
        let (scale, digits) = if m.percent { (100.0, 3) } else { (1.0, 4) };
        let f = |v: f64| format!("{:.digits$}", scale * v);
        let diff = match s.std_error {
            Some(se) => format!(
                "{:+.digits$} ± {:.digits$}",
                scale * s.mean_diff,
                scale * se
            ),
            None => format!("{:+.digits$}", scale * s.mean_diff),
        };
        [
            m.name.to_string(),
            f((m.value)(&self.combined.0)),
            f((m.value)(&self.combined.1)),
            f(s.mean_pred),
            f(s.mean_baseline),
            diff,
            s.better.to_string(),
            s.worse.to_string(),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::combine::SequenceResult;
    use crate::sequence_data::tests::{g, input, k};
    use crate::sequence_data::{Preproc, SeqData};

    #[test]
    fn hand_computed_mean_standard_error_and_counts() {
        // Differences 0.3, −0.1, 0, 0.2: mean 0.1, sample variance 0.10/3, s.e. √(0.10/12).
        let pairs = [(0.8, 0.5), (0.4, 0.5), (0.6, 0.6), (0.7, 0.5)];
        let s = PairedStat::from_pairs(&pairs, true).unwrap();
        assert!((s.mean_pred - 0.625).abs() < 1e-12);
        assert!((s.mean_baseline - 0.525).abs() < 1e-12);
        assert!((s.mean_diff - 0.1).abs() < 1e-12);
        assert!((s.std_error.unwrap() - (0.10f64 / 12.0).sqrt()).abs() < 1e-12);
        assert_eq!((s.better, s.worse), (2, 1));
        let lower = PairedStat::from_pairs(&pairs, false).unwrap();
        assert_eq!((lower.better, lower.worse), (1, 2));
    }

    #[test]
    fn one_pair_has_no_standard_error_and_none_is_nothing() {
        let s = PairedStat::from_pairs(&[(0.5, 0.25)], true).unwrap();
        assert_eq!(s.std_error, None);
        assert_eq!((s.better, s.worse), (1, 0));
        assert!(PairedStat::from_pairs(&[], true).is_none());
    }

    /// One 10×10 ground-truth box on each of two frames; the tracker finds it on `found` of them.
    fn evaluation(names: &[&str], found: u32) -> Evaluation {
        let b = [0.0, 0.0, 10.0, 10.0];
        let gt = vec![g(0, 1, b), g(1, 1, b)];
        let trk = (0..found).map(|f| k(f, 1, b)).collect();
        let data = SeqData::build(&input(2, gt, trk), Preproc::None).unwrap();
        let result = SequenceResult::evaluate(&data).unwrap();
        Evaluation::new(
            names
                .iter()
                .map(|n| (n.to_string(), result.clone()))
                .collect(),
        )
    }

    #[test]
    fn compares_evaluations_by_sequence_name() {
        let pred = evaluation(&["a", "b"], 2);
        let base = evaluation(&["b", "a"], 1);
        let c = PairedComparison::new(&pred, &base).unwrap();
        assert_eq!(c.sequences, 2);
        let (m, hota) = &c.rows[0];
        assert_eq!(m.name, "HOTA");
        assert_eq!((hota.better, hota.worse), (2, 0));
        assert_eq!(hota.std_error, Some(0.0));
        assert!((hota.mean_pred - 1.0).abs() < 1e-12);
        assert!(hota.mean_diff > 0.0);
        let t = c.table();
        assert_eq!(t.lines().count(), 2 + METRICS.len());
        assert!(t.contains("over 2 sequences"));
        assert!(
            t.lines()
                .any(|l| l.starts_with("HOTA") && l.contains("100.000"))
        );
    }

    #[test]
    fn different_sequence_sets_are_an_error() {
        let pred = evaluation(&["a", "b"], 2);
        for base in [evaluation(&["a"], 2), evaluation(&["a", "c"], 2)] {
            let err = PairedComparison::new(&pred, &base).unwrap_err().to_string();
            assert!(err.contains("baseline"), "{err}");
        }
        let err = PairedComparison::new(&evaluation(&["a"], 2), &evaluation(&["a", "b"], 2));
        assert!(err.is_err());
    }
}
