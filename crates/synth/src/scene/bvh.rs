//! The bounding-volume hierarchy over a world's static primitives and its ray traversal.

use super::shapes::Prim;
use crate::math::Vec3;

/// A BVH node: internal nodes have `count == 0`, children `index + 1` and `right`.
#[derive(Debug, Clone)]
struct Node {
    min: [f64; 3],
    max: [f64; 3],
    start: u32,
    count: u32,
    right: u32,
}

/// A bounding-volume hierarchy (median split on the widest centroid axis).
#[derive(Debug, Clone, Default)]
pub(super) struct Bvh {
    nodes: Vec<Node>,
    order: Vec<u32>,
}

const LEAF_SIZE: usize = 2;

impl Bvh {
    pub(super) fn build(prims: &[Prim]) -> Self {
        let boxes: Vec<_> = prims.iter().map(|p| p.shape.aabb()).collect();
        let mut order: Vec<u32> = (0..prims.len() as u32).collect();
        let mut nodes = Vec::new();
        if !prims.is_empty() {
            Self::build_node(&boxes, &mut order, 0, &mut nodes);
        }
        Self { nodes, order }
    }

    fn build_node(
        boxes: &[([f64; 3], [f64; 3])],
        order: &mut [u32],
        start: usize,
        nodes: &mut Vec<Node>,
    ) -> usize {
        let mut min = [f64::INFINITY; 3];
        let mut max = [f64::NEG_INFINITY; 3];
        let mut cmin = [f64::INFINITY; 3];
        let mut cmax = [f64::NEG_INFINITY; 3];
        for &i in order.iter() {
            let (lo, hi) = boxes[i as usize];
            for k in 0..3 {
                min[k] = min[k].min(lo[k]);
                max[k] = max[k].max(hi[k]);
                let c = 0.5 * (lo[k] + hi[k]);
                cmin[k] = cmin[k].min(c);
                cmax[k] = cmax[k].max(c);
            }
        }
        let index = nodes.len();
        nodes.push(Node {
            min,
            max,
            start: start as u32,
            count: order.len() as u32,
            right: 0,
        });
        if order.len() <= LEAF_SIZE {
            return index;
        }
        let axis = (0..3)
            .max_by(|&a, &b| (cmax[a] - cmin[a]).total_cmp(&(cmax[b] - cmin[b])))
            .unwrap_or(0);
        order.sort_by(|&a, &b| {
            let ca = boxes[a as usize].0[axis] + boxes[a as usize].1[axis];
            let cb = boxes[b as usize].0[axis] + boxes[b as usize].1[axis];
            ca.total_cmp(&cb).then(a.cmp(&b))
        });
        let mid = order.len() / 2;
        let (left, right) = order.split_at_mut(mid);
        nodes[index].count = 0;
        Self::build_node(boxes, left, start, nodes);
        let r = Self::build_node(boxes, right, start + mid, nodes);
        nodes[index].right = r as u32;
        index
    }

    /// Nearest hit among `prims`: (t, prim index, local normal).
    pub(super) fn trace(
        &self,
        prims: &[Prim],
        o: Vec3,
        d: Vec3,
        t_max: f64,
    ) -> Option<(f64, usize, Vec3)> {
        if self.nodes.is_empty() {
            return None;
        }
        let inv = [1.0 / d.x, 1.0 / d.y, 1.0 / d.z];
        let oa = [o.x, o.y, o.z];
        let mut best: Option<(f64, usize, Vec3)> = None;
        let mut best_t = t_max;
        slab(&self.nodes[0].min, &self.nodes[0].max, &oa, &inv, best_t)?;
        // Stack of (node, entry t); children are visited nearest first.
        let mut stack = [(0u32, 0f64); 64];
        let mut sp = 1;
        while sp > 0 {
            sp -= 1;
            let (ni, t_entry) = stack[sp];
            if t_entry > best_t {
                continue;
            }
            let node = &self.nodes[ni as usize];
            if node.count > 0 {
                let s = node.start as usize;
                for &pi in &self.order[s..s + node.count as usize] {
                    let pi = pi as usize;
                    if let Some((t, n)) = prims[pi].shape.intersect(o, d, best_t) {
                        best_t = t;
                        best = Some((t, pi, n));
                    }
                }
            } else {
                let (a, b) = (ni + 1, node.right);
                let ta = slab(
                    &self.nodes[a as usize].min,
                    &self.nodes[a as usize].max,
                    &oa,
                    &inv,
                    best_t,
                );
                let tb = slab(
                    &self.nodes[b as usize].min,
                    &self.nodes[b as usize].max,
                    &oa,
                    &inv,
                    best_t,
                );
                match (ta, tb) {
                    (Some(ta), Some(tb)) => {
                        let (near, far) = if ta <= tb {
                            ((a, ta), (b, tb))
                        } else {
                            ((b, tb), (a, ta))
                        };
                        stack[sp] = far;
                        stack[sp + 1] = near;
                        sp += 2;
                    }
                    (Some(ta), None) => {
                        stack[sp] = (a, ta);
                        sp += 1;
                    }
                    (None, Some(tb)) => {
                        stack[sp] = (b, tb);
                        sp += 1;
                    }
                    (None, None) => {}
                }
            }
        }
        best
    }
}

/// Ray / axis-aligned box overlap on (0, t_max): the entry parameter.
#[inline]
fn slab(min: &[f64; 3], max: &[f64; 3], o: &[f64; 3], inv: &[f64; 3], t_max: f64) -> Option<f64> {
    let mut t0 = 0.0f64;
    let mut t1 = t_max;
    for k in 0..3 {
        let a = (min[k] - o[k]) * inv[k];
        let b = (max[k] - o[k]) * inv[k];
        // f64::min/max drop a NaN (0 * inf on a face), keeping the other bound.
        t0 = t0.max(a.min(b));
        t1 = t1.min(a.max(b));
    }
    (t0 <= t1).then_some(t0)
}

#[cfg(test)]
mod tests {
    use crate::noise::Rng;
    use crate::scene::{DriveStyle, World};

    use super::*;

    #[test]
    fn bvh_agrees_with_brute_force() {
        let arterial = DriveStyle {
            arterial: true,
            lanes: 3,
            ego_lane: 1,
            appearance: None,
            congested: true,
            survey_paint: true,
        };
        for style in [DriveStyle::city(), arterial] {
            agrees_with_brute_force(&style);
        }
    }

    fn agrees_with_brute_force(style: &DriveStyle) {
        let mut rng = Rng::new(5);
        let w = World::generate(&mut rng, 0.0, 80.0, 10.0, true, style);
        let mut r = Rng::new(9);
        for _ in 0..500 {
            let o = Vec3::new(r.range(0.0, 80.0), r.range(-1.5, 1.5), r.range(0.5, 2.0));
            let d = Vec3::new(r.range(-1.0, 1.0), r.range(-1.0, 1.0), r.range(-0.5, 0.5));
            let fast = w.bvh.trace(&w.prims, o, d, 200.0).map(|h| h.0);
            let slow = w
                .prims
                .iter()
                .filter_map(|p| p.shape.intersect(o, d, 200.0).map(|h| h.0))
                .min_by(f64::total_cmp);
            assert_eq!(fast, slow, "ray {o:?} {d:?}");
        }
    }
}
