//! Box conversions and overlap measures. Boxes are normalised `(cx, cy, w, h)` unless the name
//! says `xyxy`. Host versions (f64) feed the matcher; the tensor version feeds the loss.

use burn::tensor::{Tensor, backend::Backend};

/// Added to the union and to the enclosing area so that degenerate boxes give finite values
/// (the value the reference implementation uses).
pub(crate) const EPS: f64 = 1e-7;

/// A dense row-major matrix of pairwise values between two box sets.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct PairMatrix {
    /// Number of rows (first box set).
    pub rows: usize,
    /// Number of columns (second box set).
    pub cols: usize,
    /// `rows × cols` values, row-major.
    pub values: Vec<f64>,
}

impl PairMatrix {
    /// The value at row `i`, column `j`; panics when out of range, like slice indexing.
    pub(crate) fn get(&self, i: usize, j: usize) -> f64 {
        self.values[i * self.cols + j]
    }

    fn from_fn(rows: usize, cols: usize, f: impl Fn(usize, usize) -> f64) -> Self {
        let values = (0..rows)
            .flat_map(|i| (0..cols).map(move |j| (i, j)))
            .map(|(i, j)| f(i, j))
            .collect();
        PairMatrix { rows, cols, values }
    }
}

/// `(cx, cy, w, h)` → `(x1, y1, x2, y2)`.
pub(crate) fn cxcywh_to_xyxy(b: [f64; 4]) -> [f64; 4] {
    let [cx, cy, w, h] = b;
    [cx - 0.5 * w, cy - 0.5 * h, cx + 0.5 * w, cy + 0.5 * h]
}

/// `(x1, y1, x2, y2)` → `(cx, cy, w, h)`.
#[cfg(test)]
pub(crate) fn xyxy_to_cxcywh(b: [f64; 4]) -> [f64; 4] {
    let [x1, y1, x2, y2] = b;
    [0.5 * (x1 + x2), 0.5 * (y1 + y2), x2 - x1, y2 - y1]
}

fn widen(b: [f32; 4]) -> [f64; 4] {
    b.map(f64::from)
}

/// IoU and GIoU of two `(cx, cy, w, h)` boxes.
fn iou_giou(a: [f64; 4], b: [f64; 4]) -> (f64, f64) {
    let [ax1, ay1, ax2, ay2] = cxcywh_to_xyxy(a);
    let [bx1, by1, bx2, by2] = cxcywh_to_xyxy(b);
    let iw = (ax2.min(bx2) - ax1.max(bx1)).max(0.0);
    let ih = (ay2.min(by2) - ay1.max(by1)).max(0.0);
    let inter = iw * ih;
    let union = (ax2 - ax1) * (ay2 - ay1) + (bx2 - bx1) * (by2 - by1) - inter + EPS;
    let iou = inter / union;
    let enclosing = (ax2.max(bx2) - ax1.min(bx1)) * (ay2.max(by2) - ay1.min(by1)) + EPS;
    (iou, iou - (enclosing - union) / enclosing)
}

/// Pairwise IoU between every box of `a` (rows) and every box of `b` (columns).
#[cfg(test)]
pub(crate) fn pairwise_iou(a: &[[f32; 4]], b: &[[f32; 4]]) -> PairMatrix {
    PairMatrix::from_fn(a.len(), b.len(), |i, j| {
        iou_giou(widen(a[i]), widen(b[j])).0
    })
}

/// Pairwise generalised IoU (Rezatofighi et al., CVPR 2019), in `[-1, 1]`.
pub(crate) fn pairwise_giou(a: &[[f32; 4]], b: &[[f32; 4]]) -> PairMatrix {
    PairMatrix::from_fn(a.len(), b.len(), |i, j| {
        iou_giou(widen(a[i]), widen(b[j])).1
    })
}

/// Element-wise GIoU of two `[N, 4]` tensors of `(cx, cy, w, h)` boxes → `[N]`; differentiable.
pub(crate) fn giou_tensor<B: Backend>(a: Tensor<B, 2>, b: Tensor<B, 2>) -> Tensor<B, 1> {
    let [ax1, ay1, ax2, ay2] = corners(a);
    let [bx1, by1, bx2, by2] = corners(b);
    let iw = (ax2.clone().min_pair(bx2.clone()) - ax1.clone().max_pair(bx1.clone())).clamp_min(0.0);
    let ih = (ay2.clone().min_pair(by2.clone()) - ay1.clone().max_pair(by1.clone())).clamp_min(0.0);
    let inter = iw * ih;
    let area_a = (ax2.clone() - ax1.clone()) * (ay2.clone() - ay1.clone());
    let area_b = (bx2.clone() - bx1.clone()) * (by2.clone() - by1.clone());
    let union = area_a + area_b - inter.clone() + EPS;
    let iou = inter / union.clone();
    let ew = ax2.max_pair(bx2) - ax1.min_pair(bx1);
    let eh = ay2.max_pair(by2) - ay1.min_pair(by1);
    let enclosing = ew * eh + EPS;
    let giou = iou - (enclosing.clone() - union) / enclosing;
    giou.squeeze_dim::<1>(1)
}

/// Splits `[N, 4]` `(cx, cy, w, h)` boxes into four `[N, 1]` corner columns `x1, y1, x2, y2`.
fn corners<B: Backend>(boxes: Tensor<B, 2>) -> [Tensor<B, 2>; 4] {
    let column = |i| boxes.clone().narrow(1, i, 1);
    let (cx, cy, half_w, half_h) = (column(0), column(1), column(2) * 0.5, column(3) * 0.5);
    [
        cx.clone() - half_w.clone(),
        cy.clone() - half_h.clone(),
        cx + half_w,
        cy + half_h,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::backend::{Autodiff, NdArray};
    use burn::tensor::TensorData;

    type B = NdArray<f32>;

    #[test]
    fn conversions_round_trip() {
        let b = [0.4, 0.6, 0.2, 0.1];
        let xyxy = cxcywh_to_xyxy(b);
        let back = xyxy_to_cxcywh(xyxy);
        // x1 = 0.4 − 0.1, y1 = 0.6 − 0.05, x2 = 0.4 + 0.1, y2 = 0.6 + 0.05.
        for (got, want) in xyxy.iter().zip([0.3, 0.55, 0.5, 0.65]) {
            assert!((got - want).abs() < 1e-12);
        }
        for (got, want) in back.iter().zip(b) {
            assert!((got - want).abs() < 1e-12);
        }
    }

    #[test]
    fn iou_and_giou_by_hand() {
        // a = [0,0]-[2,2] (area 4), b = [1,1]-[3,3] (area 4): intersection 1, union 7,
        // enclosing [0,0]-[3,3] area 9 → IoU 1/7, GIoU 1/7 − (9−7)/9.
        let a = [[1.0, 1.0, 2.0, 2.0]];
        let b = [[2.0, 2.0, 2.0, 2.0]];
        let iou = pairwise_iou(&a, &b).get(0, 0);
        let giou = pairwise_giou(&a, &b).get(0, 0);
        assert!((iou - 1.0 / 7.0).abs() < 1e-6);
        assert!((giou - (1.0 / 7.0 - 2.0 / 9.0)).abs() < 1e-6);
    }

    #[test]
    fn disjoint_boxes_have_negative_giou_and_identical_have_one() {
        // Disjoint: [0,0]-[1,1] and [2,0]-[3,1]: IoU 0, union 2, enclosing 3×1 → GIoU −1/3.
        let a = [[0.5, 0.5, 1.0, 1.0], [0.5, 0.5, 1.0, 1.0]];
        let b = [[2.5, 0.5, 1.0, 1.0]];
        let m = pairwise_giou(&a, &b);
        assert_eq!((m.rows, m.cols), (2, 1));
        assert!((m.get(0, 0) + 1.0 / 3.0).abs() < 1e-6);
        let same = pairwise_giou(&a[..1], &a[..1]).get(0, 0);
        assert!((same - 1.0).abs() < 1e-6);
    }

    #[test]
    fn tensor_giou_matches_host_giou() {
        let a = [
            [0.3, 0.4, 0.2, 0.3],
            [0.5, 0.5, 0.1, 0.1],
            [0.2, 0.2, 0.0, 0.0],
        ];
        let b = [
            [0.35, 0.45, 0.25, 0.2],
            [0.9, 0.1, 0.1, 0.05],
            [0.2, 0.2, 0.0, 0.0],
        ];
        let device = Default::default();
        let to_tensor = |boxes: &[[f32; 4]]| {
            let flat: Vec<f32> = boxes.iter().flatten().copied().collect();
            Tensor::<B, 2>::from_data(TensorData::new(flat, [boxes.len(), 4]), &device)
        };
        let got = giou_tensor(to_tensor(&a), to_tensor(&b))
            .into_data()
            .to_vec::<f32>()
            .unwrap();
        let host = pairwise_giou(&a, &b);
        for (i, g) in got.iter().enumerate() {
            assert!(
                (f64::from(*g) - host.get(i, i)).abs() < 1e-5,
                "row {i}: {g} vs {}",
                host.get(i, i)
            );
            assert!(g.is_finite());
        }
    }

    #[test]
    fn tensor_giou_is_differentiable() {
        type A = Autodiff<B>;
        let device = Default::default();
        let a = Tensor::<A, 2>::from_data([[0.3, 0.4, 0.2, 0.3]], &device).require_grad();
        let b = Tensor::<A, 2>::from_data([[0.35, 0.45, 0.25, 0.2]], &device);
        let grads = giou_tensor(a.clone(), b).sum().backward();
        let g = a.grad(&grads).unwrap().into_data().to_vec::<f32>().unwrap();
        assert!(g.iter().all(|v| v.is_finite()));
        assert!(g.iter().any(|v| v.abs() > 1e-4), "gradient vanished: {g:?}");
    }
}
