//! The k-d tree over the target sensations (kiddo) that answers "which target is nearest" while
//! targets are still being chosen: the widths kiddo supports are fixed at compile time, so a
//! sensation is padded with zeros to the next of them.

use kiddo::float::kdtree::KdTree;
use kiddo::SquaredEuclidean;

/// The target index: a k-d tree over target sensations padded to a supported width.
pub(super) enum TargetIndex {
    K4(KdTree<f32, u64, 4, 32, u32>),
    K8(KdTree<f32, u64, 8, 32, u32>),
    K12(KdTree<f32, u64, 12, 32, u32>),
    K16(KdTree<f32, u64, 16, 32, u32>),
    K20(KdTree<f32, u64, 20, 32, u32>),
    K24(KdTree<f32, u64, 24, 32, u32>),
    K32(KdTree<f32, u64, 32, 32, u32>),
    K48(KdTree<f32, u64, 48, 32, u32>),
    K64(KdTree<f32, u64, 64, 32, u32>),
}

macro_rules! with_index {
    ($index:expr, $tree:ident, $k:ident, $body:expr) => {
        match $index {
            TargetIndex::K4($tree) => {
                const $k: usize = 4;
                $body
            }
            TargetIndex::K8($tree) => {
                const $k: usize = 8;
                $body
            }
            TargetIndex::K12($tree) => {
                const $k: usize = 12;
                $body
            }
            TargetIndex::K16($tree) => {
                const $k: usize = 16;
                $body
            }
            TargetIndex::K20($tree) => {
                const $k: usize = 20;
                $body
            }
            TargetIndex::K24($tree) => {
                const $k: usize = 24;
                $body
            }
            TargetIndex::K32($tree) => {
                const $k: usize = 32;
                $body
            }
            TargetIndex::K48($tree) => {
                const $k: usize = 48;
                $body
            }
            TargetIndex::K64($tree) => {
                const $k: usize = 64;
                $body
            }
        }
    };
}

fn padded<const K: usize>(s: &[f32]) -> [f32; K] {
    let mut out = [0f32; K];
    out[..s.len()].copy_from_slice(s);
    out
}

impl TargetIndex {
    pub(super) fn new(fields: usize) -> TargetIndex {
        match fields {
            0..=4 => TargetIndex::K4(KdTree::new()),
            5..=8 => TargetIndex::K8(KdTree::new()),
            9..=12 => TargetIndex::K12(KdTree::new()),
            13..=16 => TargetIndex::K16(KdTree::new()),
            17..=20 => TargetIndex::K20(KdTree::new()),
            21..=24 => TargetIndex::K24(KdTree::new()),
            25..=32 => TargetIndex::K32(KdTree::new()),
            33..=48 => TargetIndex::K48(KdTree::new()),
            _ => TargetIndex::K64(KdTree::new()),
        }
    }

    pub(super) fn add(&mut self, s: &[f32], id: u64) {
        with_index!(self, tree, K, tree.add(&padded::<K>(s), id))
    }

    /// (id, squared distance) of the nearest target.
    pub(super) fn nearest(&self, s: &[f32]) -> Option<(usize, f32)> {
        with_index!(self, tree, K, {
            if tree.size() == 0 {
                None
            } else {
                let nn = tree.nearest_one::<SquaredEuclidean>(&padded::<K>(s));
                Some((nn.item as usize, nn.distance))
            }
        })
    }
}
