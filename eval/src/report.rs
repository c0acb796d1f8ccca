//! The reported numbers of a sequence, the JSON document and the text table.

use serde::Serialize;

use crate::combine::SequenceResult;

/// Name of the combined row, in the table and as the JSON key.
pub(crate) const COMBINED: &str = "COMBINED";

/// The reported metrics: fractions in `[0, 1]` (MOTA can be negative) and integer counts.
/// Serialised with exactly the keys of the `eval --json` interface.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Summary {
    /// HOTA, mean over α of √(DetA·AssA).
    #[serde(rename = "HOTA")]
    pub hota: f64,
    /// Detection accuracy.
    #[serde(rename = "DetA")]
    pub det_a: f64,
    /// Association accuracy.
    #[serde(rename = "AssA")]
    pub ass_a: f64,
    /// Localisation accuracy.
    #[serde(rename = "LocA")]
    pub loc_a: f64,
    /// Detection recall.
    #[serde(rename = "DetRe")]
    pub det_re: f64,
    /// Detection precision.
    #[serde(rename = "DetPr")]
    pub det_pr: f64,
    /// Association recall.
    #[serde(rename = "AssRe")]
    pub ass_re: f64,
    /// Association precision.
    #[serde(rename = "AssPr")]
    pub ass_pr: f64,
    /// Multiple-object tracking accuracy.
    #[serde(rename = "MOTA")]
    pub mota: f64,
    /// Multiple-object tracking precision (mean IoU of the matches).
    #[serde(rename = "MOTP")]
    pub motp: f64,
    /// Identity switches.
    #[serde(rename = "IDSW")]
    pub idsw: u64,
    /// Fragmentations.
    #[serde(rename = "Frag")]
    pub frag: u64,
    /// Mostly tracked.
    #[serde(rename = "MT")]
    pub mt: u64,
    /// Partially tracked.
    #[serde(rename = "PT")]
    pub pt: u64,
    /// Mostly lost.
    #[serde(rename = "ML")]
    pub ml: u64,
    /// CLEAR true positives.
    #[serde(rename = "CLR_TP")]
    pub clr_tp: u64,
    /// CLEAR false negatives.
    #[serde(rename = "CLR_FN")]
    pub clr_fn: u64,
    /// CLEAR false positives.
    #[serde(rename = "CLR_FP")]
    pub clr_fp: u64,
    /// Identity F1.
    #[serde(rename = "IDF1")]
    pub idf1: f64,
    /// Identity precision.
    #[serde(rename = "IDP")]
    pub idp: f64,
    /// Identity recall.
    #[serde(rename = "IDR")]
    pub idr: f64,
    /// Identity true positives.
    #[serde(rename = "IDTP")]
    pub idtp: u64,
    /// Identity false negatives.
    #[serde(rename = "IDFN")]
    pub idfn: u64,
    /// Identity false positives.
    #[serde(rename = "IDFP")]
    pub idfp: u64,
    /// OSPA(2) (lower is better; the mean over sequences when combined).
    #[serde(rename = "OSPA")]
    pub ospa: f64,
}

/// The results of an evaluation: each sequence, in order, and their combination.
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    /// Per sequence, by name.
    pub sequences: Vec<(String, SequenceResult)>,
    /// All sequences combined.
    pub combined: SequenceResult,
}

impl Evaluation {
    /// Combines the per-sequence results.
    pub(crate) fn new(sequences: Vec<(String, SequenceResult)>) -> Self {
        let combined =
            SequenceResult::combine(&sequences.iter().map(|(_, r)| r).collect::<Vec<_>>());
        Self {
            sequences,
            combined,
        }
    }

    /// `(name, summary)` rows: the sequences, then `COMBINED`.
    pub fn rows(&self) -> Vec<(&str, Summary)> {
        let mut rows: Vec<(&str, Summary)> = self
            .sequences
            .iter()
            .map(|(n, r)| (n.as_str(), r.summary()))
            .collect();
        rows.push((COMBINED, self.combined.summary()));
        rows
    }

    /// The JSON document `{"<seq>": {...}, ..., "COMBINED": {...}}`, pretty-printed, with the
    /// sequences in order and the keys in interface order.
    pub fn to_json(&self) -> String {
        let rows = self.rows();
        let mut out = String::from("{\n");
        for (i, (name, summary)) in rows.iter().enumerate() {
            // Serialising plain numbers and a string cannot fail.
            let key = serde_json::to_string(name).unwrap_or_default();
            let value = serde_json::to_string_pretty(summary)
                .unwrap_or_default()
                .replace('\n', "\n  ");
            let sep = if i + 1 < rows.len() { "," } else { "" };
            out.push_str(&format!("  {key}: {value}{sep}\n"));
        }
        out.push_str("}\n");
        out
    }

    /// The text table: HOTA, CLEAR and Identity/OSPA blocks, fractions shown as percentages.
    pub fn table(&self) -> String {
        let rows = self.rows();
        // One name width for all blocks, so that their columns start at the same place.
        let width = rows
            .iter()
            .map(|(n, _)| n.len())
            .chain(BLOCKS.iter().map(|b| b.title.len()))
            .max()
            .unwrap_or(0);
        let mut out = String::new();
        for block in &BLOCKS {
            let head = std::iter::once(block.title).chain(block.heads.iter().copied());
            let lines = std::iter::once(head.map(String::from).collect())
                .chain(rows.iter().map(|(name, s)| {
                    let mut line = vec![name.to_string()];
                    line.extend((block.cells)(s));
                    line
                }))
                .collect::<Vec<_>>();
            out.push_str(&columns(&lines, width));
            out.push('\n');
        }
        out
    }
}

/// Lays out rows of cells as text columns two spaces apart: the first column left-aligned and
/// at least `min_first` characters wide, the others right-aligned to their widest cell.
pub(crate) fn columns(rows: &[Vec<String>], min_first: usize) -> String {
    let n = rows.iter().map(Vec::len).max().unwrap_or(0);
    let widths: Vec<usize> = (0..n)
        .map(|c| {
            rows.iter()
                .filter_map(|r| r.get(c).map(String::len))
                .max()
                .unwrap_or(0)
        })
        .collect();
    let mut out = String::new();
    for row in rows {
        for (c, (cell, w)) in row.iter().zip(&widths).enumerate() {
            if c == 0 {
                let w = (*w).max(min_first);
                out.push_str(&format!("{cell:<w$}"));
            } else {
                out.push_str(&format!("  {cell:>w$}"));
            }
        }
        out.push('\n');
    }
    out
}

/// One block of the text table: a title, column heads and the cells of a row.
struct Block {
    title: &'static str,
    heads: &'static [&'static str],
    cells: fn(&Summary) -> Vec<String>,
}

fn pct(v: f64) -> String {
    format!("{:.3}", 100.0 * v)
}

const BLOCKS: [Block; 3] = [
    Block {
        title: "HOTA (%)",
        heads: &[
            "HOTA", "DetA", "AssA", "LocA", "DetRe", "DetPr", "AssRe", "AssPr",
        ],
        cells: |s| {
            [
                s.hota, s.det_a, s.ass_a, s.loc_a, s.det_re, s.det_pr, s.ass_re, s.ass_pr,
            ]
            .map(pct)
            .to_vec()
        },
    },
    Block {
        title: "CLEAR",
        heads: &[
            "MOTA%", "MOTP%", "IDSW", "Frag", "MT", "PT", "ML", "TP", "FN", "FP",
        ],
        cells: |s| {
            let mut v = vec![pct(s.mota), pct(s.motp)];
            v.extend(
                [
                    s.idsw, s.frag, s.mt, s.pt, s.ml, s.clr_tp, s.clr_fn, s.clr_fp,
                ]
                .map(|x| x.to_string()),
            );
            v
        },
    },
    Block {
        title: "Identity / OSPA",
        heads: &["IDF1%", "IDP%", "IDR%", "IDTP", "IDFN", "IDFP", "OSPA"],
        cells: |s| {
            let mut v = vec![pct(s.idf1), pct(s.idp), pct(s.idr)];
            v.extend([s.idtp, s.idfn, s.idfp].map(|x| x.to_string()));
            v.push(format!("{:.4}", s.ospa));
            v
        },
    },
];

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sequence_data::tests::{g, input, k};
    use crate::sequence_data::{Preproc, SeqData};

    fn evaluation() -> Evaluation {
        let b = [0.0, 0.0, 10.0, 10.0];
        let data =
            SeqData::build(&input(1, vec![g(0, 1, b)], vec![k(0, 1, b)]), Preproc::None).unwrap();
        Evaluation::new(vec![(
            "seq-1".into(),
            SequenceResult::evaluate(&data).unwrap(),
        )])
    }

    #[test]
    fn json_has_exactly_the_interface_keys_in_order() {
        let text = evaluation().to_json();
        let doc: serde_json::Value = serde_json::from_str(&text).unwrap();
        let obj = doc.as_object().unwrap();
        assert_eq!(obj.len(), 2);
        assert!(text.find("\"seq-1\"").unwrap() < text.find("\"COMBINED\"").unwrap());
        let keys = "HOTA DetA AssA LocA DetRe DetPr AssRe AssPr MOTA MOTP IDSW Frag MT PT ML CLR_TP CLR_FN CLR_FP IDF1 IDP IDR IDTP IDFN IDFP OSPA";
        let want: Vec<&str> = keys.split(' ').collect();
        let seq = obj["seq-1"].as_object().unwrap();
        assert_eq!(seq.len(), want.len());
        let mut last = 0;
        for k in &want {
            assert!(seq.contains_key(*k), "{k}");
            let at = text.find(&format!("\"{k}\":")).unwrap();
            assert!(at > last, "{k} out of order");
            last = at;
        }
        assert_eq!(obj["COMBINED"]["HOTA"], 1.0);
        for k in [
            "IDSW", "Frag", "MT", "PT", "ML", "CLR_TP", "CLR_FN", "CLR_FP", "IDTP", "IDFN", "IDFP",
        ] {
            assert!(obj["COMBINED"][k].is_u64(), "{k}");
        }
    }

    #[test]
    fn columns_align_the_first_left_and_the_rest_right() {
        let rows = [["a", "1", "xyz"], ["bcd", "22", "q"]].map(|r| r.map(String::from).to_vec());
        assert_eq!(columns(&rows, 0), "a     1  xyz\nbcd  22    q\n");
        assert_eq!(columns(&rows, 5), "a       1  xyz\nbcd    22    q\n");
    }

    #[test]
    fn table_lists_every_row_in_each_block() {
        let t = evaluation().table();
        assert_eq!(t.matches("seq-1").count(), 3);
        assert_eq!(t.matches(COMBINED).count(), 3);
        assert!(t.contains("100.000"));
    }
}
