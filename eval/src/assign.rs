//! Linear assignment through `lsap` (a translation of SciPy's `linear_sum_assignment`, as
//! TrackEval uses), and a maximum-weight matching on sparse bipartite graphs.

use crate::error::{EvalError, Result};

/// A weighted edge `(left, right, weight)` of a bipartite graph.
type Edge = (u32, u32, f64);

/// Reusable buffers for dense per-frame assignments.
#[derive(Debug, Default)]
pub(crate) struct Assigner {
    cost: Vec<f64>,
    col_used: Vec<bool>,
    edges: Vec<(u32, u32, f64)>,
}

impl Assigner {
    /// Solves the rectangular assignment maximising the non-negative scores `score(i, j)` of a
    /// `rows × cols` matrix, and calls `pair(i, j, score)` for each assigned pair with a
    /// positive score (pairs of score 0 carry no information for the metrics).
    ///
    /// Only positive entries can change the optimum, so the matrix is split into the connected
    /// components of its positive entries: a component with one entry is taken as it is, a
    /// larger one goes to `lsap`. This finds the same pairs as one `lsap` call on the whole
    /// matrix whenever the optimum is unique; when two positive scores in one row or column are
    /// exactly equal (duplicate boxes: a tie SciPy breaks by position), the whole matrix goes to
    /// `lsap` so the tie breaks as in TrackEval.
    pub(crate) fn maximise(
        &mut self,
        rows: usize,
        cols: usize,
        score: impl Fn(usize, usize) -> f64,
        mut pair: impl FnMut(usize, usize, f64),
    ) -> Result<()> {
        if rows == 0 || cols == 0 {
            return Ok(());
        }
        self.cost.clear();
        for i in 0..rows {
            self.cost.extend((0..cols).map(|j| score(i, j)));
        }
        if self.conflict_free(rows, cols) {
            for (ix, &x) in self.cost.iter().enumerate().filter(|(_, x)| **x > 0.0) {
                pair(ix / cols, ix % cols, x);
            }
            return Ok(());
        }
        self.edges.clear();
        for (ix, &x) in self.cost.iter().enumerate().filter(|(_, x)| **x > 0.0) {
            self.edges.push(((ix / cols) as u32, (ix % cols) as u32, x));
        }
        if has_equal_scores_in_a_line(&mut self.edges) {
            return solve_dense(rows, cols, &self.cost, &mut pair);
        }
        for group in Components::new(&self.edges).groups() {
            if let [(i, j, x)] = group {
                pair(*i as usize, *j as usize, *x);
                continue;
            }
            let (lefts, rights) = local_ids(group);
            let (n, m) = (lefts.len(), rights.len());
            let mut w = vec![0.0; n * m];
            for &(l, r, x) in group {
                w[index_of(&lefts, l) * m + index_of(&rights, r)] = x;
            }
            solve_dense(n, m, &w, |a, b, x| {
                pair(lefts[a] as usize, rights[b] as usize, x)
            })?;
        }
        Ok(())
    }

    /// Whether every row and every column of the cost matrix has at most one positive entry.
    fn conflict_free(&mut self, rows: usize, cols: usize) -> bool {
        self.col_used.clear();
        self.col_used.resize(cols, false);
        for row in self.cost.chunks_exact(cols).take(rows) {
            let mut in_row = 0;
            for (j, _) in row.iter().enumerate().filter(|(_, x)| **x > 0.0) {
                in_row += 1;
                if in_row > 1 || std::mem::replace(&mut self.col_used[j], true) {
                    return false;
                }
            }
        }
        true
    }
}

/// `lsap` on a dense row-major `rows × cols` matrix, maximising; reports the assigned pairs
/// with a positive score.
fn solve_dense(
    rows: usize,
    cols: usize,
    cost: &Vec<f64>,
    mut pair: impl FnMut(usize, usize, f64),
) -> Result<()> {
    let (r, c) =
        lsap::solve(rows, cols, cost, true).map_err(|e| EvalError::Assignment(e.to_string()))?;
    for (&i, &j) in r.iter().zip(&c) {
        let x = cost[i * cols + j];
        if x > 0.0 {
            pair(i, j, x);
        }
    }
    Ok(())
}

/// Whether two edges of one row, or of one column, have exactly the same score. Reorders
/// `edges`.
fn has_equal_scores_in_a_line(edges: &mut [Edge]) -> bool {
    let dup = |e: &[Edge], same: fn(&Edge, &Edge) -> bool| {
        e.windows(2).any(|w| same(&w[0], &w[1]) && w[0].2 == w[1].2)
    };
    edges.sort_unstable_by(|a, b| {
        (a.0, a.2)
            .partial_cmp(&(b.0, b.2))
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    if dup(edges, |a, b| a.0 == b.0) {
        return true;
    }
    edges.sort_unstable_by(|a, b| {
        (a.1, a.2)
            .partial_cmp(&(b.1, b.2))
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    dup(edges, |a, b| a.1 == b.1)
}

/// The largest total weight of a matching in the bipartite graph given by `edges`
/// `(left, right, weight ≥ 0)`, with distinct `(left, right)` pairs.
///
/// Equal to the optimum of a dense rectangular assignment where absent pairs weigh 0, but
/// solved per connected component, so a tracker with thousands of ids stays cheap.
pub(crate) fn max_weight_matching(edges: &[(u32, u32, f64)]) -> Result<f64> {
    let mut total = 0.0;
    for group in Components::new(edges).groups() {
        let (lefts, rights) = local_ids(group);
        let (n, m) = (lefts.len(), rights.len());
        let mut w = vec![0.0; n * m];
        for &(l, r, x) in group {
            w[index_of(&lefts, l) * m + index_of(&rights, r)] = x;
        }
        solve_dense(n, m, &w, |_, _, x| total += x)?;
    }
    Ok(total)
}

/// Position of `x` in the sorted, deduplicated `ids`.
fn index_of(ids: &[u32], x: u32) -> usize {
    ids.binary_search(&x).unwrap_or_default()
}

/// The sorted distinct left and right ids of a group of edges.
fn local_ids(group: &[(u32, u32, f64)]) -> (Vec<u32>, Vec<u32>) {
    let mut lefts: Vec<u32> = group.iter().map(|e| e.0).collect();
    let mut rights: Vec<u32> = group.iter().map(|e| e.1).collect();
    for v in [&mut lefts, &mut rights] {
        v.sort_unstable();
        v.dedup();
    }
    (lefts, rights)
}

/// Edges grouped by connected component (union–find over left ids and right ids).
struct Components {
    edges: Vec<(u32, u32, f64)>,
    bounds: Vec<usize>,
}

impl Components {
    fn new(edges: &[(u32, u32, f64)]) -> Self {
        let nl = edges.iter().map(|e| e.0 as usize + 1).max().unwrap_or(0);
        let nr = edges.iter().map(|e| e.1 as usize + 1).max().unwrap_or(0);
        let mut parent: Vec<usize> = (0..nl + nr).collect();
        for &(l, r, _) in edges {
            let (a, b) = (
                find(&mut parent, l as usize),
                find(&mut parent, nl + r as usize),
            );
            parent[a] = b;
        }
        let mut keyed: Vec<(usize, (u32, u32, f64))> = edges
            .iter()
            .map(|&e| (find(&mut parent, e.0 as usize), e))
            .collect();
        keyed.sort_unstable_by_key(|&(c, (l, r, _))| (c, l, r));
        let mut bounds = vec![0];
        for i in 1..keyed.len() {
            if keyed[i].0 != keyed[i - 1].0 {
                bounds.push(i);
            }
        }
        bounds.push(keyed.len());
        Self {
            edges: keyed.into_iter().map(|(_, e)| e).collect(),
            bounds,
        }
    }

    fn groups(&self) -> impl Iterator<Item = &[(u32, u32, f64)]> {
        self.bounds
            .windows(2)
            .filter(|w| w[1] > w[0])
            .map(|w| &self.edges[w[0]..w[1]])
    }
}

fn find(parent: &mut [usize], mut x: usize) -> usize {
    while parent[x] != x {
        parent[x] = parent[parent[x]];
        x = parent[x];
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn split_solver_equals_whole_matrix_lsap(
            (rows, cols, vals) in (1usize..7, 1usize..7).prop_flat_map(|(r, c)| {
                (Just(r), Just(c), proptest::collection::vec(prop_oneof![Just(0.0), 0.01f64..1.0], r * c))
            })
        ) {
            let mut got = vec![];
            Assigner::default().maximise(rows, cols, |i, j| vals[i * cols + j], |i, j, _| got.push((i, j))).unwrap();
            got.sort_unstable();
            let (r, c) = lsap::solve(rows, cols, &vals, true).unwrap();
            let want: Vec<(usize, usize)> = r.into_iter().zip(c).filter(|&(i, j)| vals[i * cols + j] > 0.0).collect();
            prop_assert_eq!(got, want);
        }
    }

    #[test]
    fn dense_assignment_maximises_rectangular_matrices() {
        let m = [[0.1, 0.9, 0.0], [0.8, 0.7, 0.0]];
        let mut got = vec![];
        Assigner::default()
            .maximise(2, 3, |i, j| m[i][j], |i, j, x| got.push((i, j, x)))
            .unwrap();
        assert_eq!(got, [(0, 1, 0.9), (1, 0, 0.8)]);
        // Conflict-free positive entries are taken as they are; zeros are never reported.
        let sparse = [[0.0, 0.0, 0.3], [0.6, 0.0, 0.0], [0.0, 0.0, 0.0]];
        let mut got = vec![];
        Assigner::default()
            .maximise(3, 3, |i, j| sparse[i][j], |i, j, x| got.push((i, j, x)))
            .unwrap();
        assert_eq!(got, [(0, 2, 0.3), (1, 0, 0.6)]);
        let mut tall = vec![];
        Assigner::default()
            .maximise(3, 1, |i, _| [0.2, 0.5, 0.1][i], |i, j, _| tall.push((i, j)))
            .unwrap();
        assert_eq!(tall, [(1, 0)]);
    }

    #[test]
    fn components_and_ties() {
        // Two components: {r0, r1} × {c0, c1} (needs a real assignment) and r3 × c3.
        let m = [
            [0.9, 0.8, 0.0, 0.0],
            [0.85, 0.1, 0.0, 0.0],
            [0.0; 4],
            [0.0, 0.0, 0.0, 0.4],
        ];
        let mut got = vec![];
        Assigner::default()
            .maximise(4, 4, |i, j| m[i][j], |i, j, x| got.push((i, j, x)))
            .unwrap();
        got.sort_by_key(|p| p.0);
        assert_eq!(got, [(0, 1, 0.8), (1, 0, 0.85), (3, 3, 0.4)]);
        // Exactly equal scores in a row go to the whole-matrix solver: same answer as lsap.
        let t = [[0.5, 0.5], [0.5, 0.0]];
        let mut got = vec![];
        Assigner::default()
            .maximise(2, 2, |i, j| t[i][j], |i, j, _| got.push((i, j)))
            .unwrap();
        let flat = vec![0.5, 0.5, 0.5, 0.0];
        let (r, c) = lsap::solve(2, 2, &flat, true).unwrap();
        let want: Vec<(usize, usize)> = r
            .into_iter()
            .zip(c)
            .filter(|&(i, j)| flat[i * 2 + j] > 0.0)
            .collect();
        assert_eq!(got, want);
    }

    #[test]
    fn sparse_matching_equals_brute_force() {
        // Two components: {L0,L1}×{R0,R1} and {L5}×{R9}; the greedy pick (L0,R0)=5 is not optimal.
        let edges = [(0, 0, 5.0), (0, 1, 4.0), (1, 0, 4.0), (5, 9, 2.5)];
        assert_eq!(max_weight_matching(&edges).unwrap(), 10.5);
        assert_eq!(max_weight_matching(&[]).unwrap(), 0.0);
    }
}
