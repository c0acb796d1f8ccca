//! Box geometry: IoU, GIoU, and the panorama-aware variants (wrap-aware IoU, circular centre
//! distance, wrapping a box back into `[0, W)`).

use serde::{Deserialize, Serialize};

/// An axis-aligned box in pixels: top-left corner `(x, y)`, width `w`, height `h`.
///
/// In a panorama of width `W` a box may extend past the right edge (`x + w > W`), as JRDB's
/// stitched labels do; the panorama-aware functions treat such a box as wrapping around.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct BBox {
    /// Left edge.
    pub x: f64,
    /// Top edge.
    pub y: f64,
    /// Width (non-negative).
    pub w: f64,
    /// Height (non-negative).
    pub h: f64,
}

impl BBox {
    /// A box from its top-left corner and size.
    pub const fn new(x: f64, y: f64, w: f64, h: f64) -> Self {
        Self { x, y, w, h }
    }

    /// A box from its centre and size.
    pub fn centred(cx: f64, cy: f64, w: f64, h: f64) -> Self {
        Self::new(cx - 0.5 * w, cy - 0.5 * h, w, h)
    }

    /// The box as `(cx, cy, w, h)` normalised by a `width`×`height` image: the network's form.
    pub fn to_cxcywh(&self, width: f64, height: f64) -> [f32; 4] {
        let (cx, cy) = self.center();
        [cx / width, cy / height, self.w / width, self.h / height].map(|v| v as f32)
    }

    /// Area `w · h`.
    pub fn area(&self) -> f64 {
        self.w * self.h
    }

    /// Right edge `x + w`.
    pub fn right(&self) -> f64 {
        self.x + self.w
    }

    /// Bottom edge `y + h`.
    pub fn bottom(&self) -> f64 {
        self.y + self.h
    }

    /// Centre `(x + w/2, y + h/2)`.
    pub fn center(&self) -> (f64, f64) {
        (self.x + 0.5 * self.w, self.y + 0.5 * self.h)
    }

    /// The same box moved horizontally by `dx`.
    pub fn shifted(&self, dx: f64) -> Self {
        Self {
            x: self.x + dx,
            ..*self
        }
    }

    /// Area of the intersection with `other` (0 when disjoint).
    pub fn intersection(&self, other: &BBox) -> f64 {
        let w = (self.right().min(other.right()) - self.x.max(other.x)).max(0.0);
        let h = (self.bottom().min(other.bottom()) - self.y.max(other.y)).max(0.0);
        w * h
    }

    /// Intersection over union; 0 when the union is empty.
    pub fn iou(&self, other: &BBox) -> f64 {
        let inter = self.intersection(other);
        let union = self.area() + other.area() - inter;
        if union > 0.0 { inter / union } else { 0.0 }
    }

    /// Generalised IoU (Rezatofighi et al., CVPR 2019): IoU − |C \ (A ∪ B)| / |C| with C the
    /// smallest enclosing box. In `[-1, 1]`.
    pub fn giou(&self, other: &BBox) -> f64 {
        let inter = self.intersection(other);
        let union = self.area() + other.area() - inter;
        let cw = self.right().max(other.right()) - self.x.min(other.x);
        let ch = self.bottom().max(other.bottom()) - self.y.min(other.y);
        let hull = cw * ch;
        let iou = if union > 0.0 { inter / union } else { 0.0 };
        if hull > 0.0 {
            iou - (hull - union) / hull
        } else {
            iou
        }
    }

    /// IoU on a panorama of width `width`: the best IoU over horizontal shifts of `other` by
    /// −W, 0 and +W, so boxes on either side of the 0/360° seam still overlap.
    pub fn wrap_iou(&self, other: &BBox, width: f64) -> f64 {
        [-width, 0.0, width]
            .iter()
            .map(|&dx| self.iou(&other.shifted(dx)))
            .fold(0.0, f64::max)
    }

    /// The box moved by a multiple of `width` so that its left edge lies in `[0, W)`.
    /// Its width is kept: a box crossing the seam then extends past the right edge.
    pub fn wrapped(&self, width: f64) -> Self {
        Self {
            x: self.x.rem_euclid(width),
            ..*self
        }
    }
}

/// Horizontal distance between two x positions on a circle of circumference `width`
/// (the shorter way round), in `[0, W/2]`.
#[cfg(test)]
fn circular_dx(a: f64, b: f64, width: f64) -> f64 {
    let d = (a - b).rem_euclid(width);
    d.min(width - d)
}

/// Distance between the centres of two boxes on a panorama of width `width`: horizontal
/// distance the shorter way round, vertical distance as usual.
#[cfg(test)]
fn circular_center_distance(a: &BBox, b: &BBox, width: f64) -> f64 {
    let (ax, ay) = a.center();
    let (bx, by) = b.center();
    circular_dx(ax, bx, width).hypot(ay - by)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centred_and_normalised_forms_invert_each_other() {
        let b = BBox::centred(30.0, 20.0, 10.0, 8.0);
        assert_eq!(b, BBox::new(25.0, 16.0, 10.0, 8.0));
        assert_eq!(b.to_cxcywh(60.0, 40.0), [0.5, 0.5, 10.0 / 60.0, 0.2]);
    }

    #[test]
    fn iou_of_half_overlapping_boxes() {
        let a = BBox::new(0.0, 0.0, 10.0, 10.0);
        let b = BBox::new(5.0, 0.0, 10.0, 10.0);
        assert!((a.iou(&b) - 50.0 / 150.0).abs() < 1e-12);
        assert_eq!(a.iou(&BBox::new(20.0, 0.0, 5.0, 5.0)), 0.0);
        assert_eq!(BBox::default().iou(&BBox::default()), 0.0);
    }

    #[test]
    fn giou_penalises_distance() {
        let a = BBox::new(0.0, 0.0, 1.0, 1.0);
        let b = BBox::new(2.0, 0.0, 1.0, 1.0);
        // Hull 3×1, union 2: GIoU = 0 − 1/3.
        assert!((a.giou(&b) + 1.0 / 3.0).abs() < 1e-12);
        assert!((a.giou(&a) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn wrap_iou_sees_across_the_seam() {
        let w = 100.0;
        let left = BBox::new(0.0, 0.0, 10.0, 10.0);
        let right = BBox::new(95.0, 0.0, 10.0, 10.0); // runs 5 px past the right edge
        assert_eq!(left.iou(&right), 0.0);
        assert!((left.wrap_iou(&right, w) - 50.0 / 150.0).abs() < 1e-12);
    }

    #[test]
    fn circular_distances() {
        assert!((circular_dx(1.0, 99.0, 100.0) - 2.0).abs() < 1e-12);
        assert!((circular_dx(30.0, 10.0, 100.0) - 20.0).abs() < 1e-12);
        let a = BBox::new(-5.0, 0.0, 10.0, 10.0).wrapped(100.0);
        assert!((a.x - 95.0).abs() < 1e-12);
        let d = circular_center_distance(
            &BBox::new(0.0, 0.0, 2.0, 2.0),
            &BBox::new(98.0, 3.0, 2.0, 2.0),
            100.0,
        );
        assert!((d - (4.0f64 + 9.0).sqrt()).abs() < 1e-12);
    }
}
