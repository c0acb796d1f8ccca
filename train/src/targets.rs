//! One frame's ground truth in the network's coordinates, with the identity keys that FlexiTrack
//! supervision matches on.

use omnitrack_data::clip::ClipFrame;

/// Identity of a ground-truth object within a clip. A seam clone (the copy of an object in the
/// 360° extension) is a separate identity: one FlexiTrack instance follows one image region.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub(crate) struct TrackKey {
    /// Track id from the annotations.
    pub id: u64,
    /// Whether this is the seam clone of the object.
    pub clone: bool,
}

/// The supervised objects of one frame.
#[derive(Debug, Clone, Default, PartialEq)]
pub(crate) struct FrameTargets {
    /// Normalised `(cx, cy, w, h)` boxes in the network input.
    pub boxes: Vec<[f32; 4]>,
    /// Class of each box (0: person).
    pub labels: Vec<usize>,
    /// Identity of each box.
    pub keys: Vec<TrackKey>,
}

impl FrameTargets {
    /// The targets of a prepared frame.
    pub(crate) fn from_frame(frame: &ClipFrame) -> Self {
        let mut t = Self::default();
        for target in &frame.targets {
            t.boxes.push(target.cxcywh);
            t.labels.push(0);
            t.keys.push(TrackKey {
                id: target.id,
                clone: target.is_clone,
            });
        }
        t
    }

    /// Number of objects.
    pub(crate) fn len(&self) -> usize {
        self.boxes.len()
    }

    /// Whether the frame has no object.
    pub(crate) fn is_empty(&self) -> bool {
        self.boxes.is_empty()
    }

    /// Index of the object with this identity.
    pub(crate) fn index_of(&self, key: TrackKey) -> Option<usize> {
        self.keys.iter().position(|&k| k == key)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use omnitrack_data::clip::Target;

    #[test]
    fn clones_are_separate_identities() {
        let frame = ClipFrame {
            image: vec![],
            targets: vec![
                Target {
                    id: 3,
                    cxcywh: [0.02, 0.5, 0.04, 0.3],
                    visibility: 1.0,
                    is_clone: false,
                },
                Target {
                    id: 3,
                    cxcywh: [0.98, 0.5, 0.04, 0.3],
                    visibility: 1.0,
                    is_clone: true,
                },
            ],
            number: 0,
            timestamp: 0.0,
        };
        let t = FrameTargets::from_frame(&frame);
        assert_eq!(t.len(), 2);
        assert_eq!(t.index_of(TrackKey { id: 3, clone: true }), Some(1));
        assert_eq!(
            t.index_of(TrackKey {
                id: 4,
                clone: false
            }),
            None
        );
    }
}
