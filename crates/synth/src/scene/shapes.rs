//! Analytic primitives (yawed boxes, vertical cylinders, spheres) and their ray intersection.

use super::material::Material;
use crate::math::Vec3;

/// Nearest accepted hit along a ray (self-intersection guard), metres.
pub(super) const T_MIN: f64 = 1e-4;

/// An analytic primitive.
#[derive(Debug, Clone, Copy)]
pub enum Shape {
    /// A box yawed about +z: `half` extents in its own frame, rotation
    /// (cos, sin) of the yaw.
    Box {
        center: Vec3,
        half: Vec3,
        cos: f64,
        sin: f64,
    },
    /// A vertical cylinder with a top cap.
    Cylinder {
        cx: f64,
        cy: f64,
        r: f64,
        z0: f64,
        z1: f64,
    },
    Sphere {
        center: Vec3,
        r: f64,
    },
}

#[derive(Debug, Clone, Copy)]
pub struct Prim {
    pub shape: Shape,
    pub mat: Material,
    pub moving: bool,
}

/// A nearest hit with everything shading needs.
#[derive(Debug, Clone, Copy)]
pub struct Hit {
    /// Ray parameter: the hit is `origin + t * dir` (dir need not be unit).
    pub t: f64,
    pub point: Vec3,
    /// Unit outward normal, world frame.
    pub normal: Vec3,
    /// The hit in the primitive's own frame (box/cylinder/sphere centre).
    pub local: Vec3,
    pub local_normal: Vec3,
    /// Box half extents (zero for other shapes).
    pub half: Vec3,
    pub mat: Material,
    pub moving: bool,
}

pub(super) fn yaw_box(center: Vec3, half: Vec3, yaw: f64) -> Shape {
    let (sin, cos) = yaw.sin_cos();
    Shape::Box {
        center,
        half,
        cos,
        sin,
    }
}

impl Shape {
    pub(super) fn aabb(&self) -> ([f64; 3], [f64; 3]) {
        match *self {
            Shape::Box {
                center,
                half,
                cos,
                sin,
            } => {
                let ex = cos.abs() * half.x + sin.abs() * half.y;
                let ey = sin.abs() * half.x + cos.abs() * half.y;
                (
                    [center.x - ex, center.y - ey, center.z - half.z],
                    [center.x + ex, center.y + ey, center.z + half.z],
                )
            }
            Shape::Cylinder { cx, cy, r, z0, z1 } => ([cx - r, cy - r, z0], [cx + r, cy + r, z1]),
            Shape::Sphere { center, r } => (
                [center.x - r, center.y - r, center.z - r],
                [center.x + r, center.y + r, center.z + r],
            ),
        }
    }

    /// Nearest entry `t` in (T_MIN, t_max) and the local-frame normal.
    pub(super) fn intersect(&self, o: Vec3, d: Vec3, t_max: f64) -> Option<(f64, Vec3)> {
        match *self {
            Shape::Box {
                center,
                half,
                cos,
                sin,
            } => {
                let q = o - center;
                let ol = [cos * q.x + sin * q.y, -sin * q.x + cos * q.y, q.z];
                let dl = [cos * d.x + sin * d.y, -sin * d.x + cos * d.y, d.z];
                let h = [half.x, half.y, half.z];
                let mut t_near = f64::NEG_INFINITY;
                let mut t_far = f64::INFINITY;
                let mut axis = 0;
                let mut sign = 1.0;
                for i in 0..3 {
                    if dl[i].abs() < 1e-300 {
                        if ol[i].abs() > h[i] {
                            return None;
                        }
                        continue;
                    }
                    let inv = 1.0 / dl[i];
                    let t1 = (-h[i] - ol[i]) * inv;
                    let t2 = (h[i] - ol[i]) * inv;
                    let (lo, hi, s) = if t1 < t2 {
                        (t1, t2, -1.0)
                    } else {
                        (t2, t1, 1.0)
                    };
                    if lo > t_near {
                        t_near = lo;
                        axis = i;
                        sign = s;
                    }
                    t_far = t_far.min(hi);
                }
                if t_near > t_far || t_near <= T_MIN || t_near >= t_max {
                    return None;
                }
                let mut n = [0.0; 3];
                n[axis] = sign;
                Some((t_near, Vec3::new(n[0], n[1], n[2])))
            }
            Shape::Cylinder { cx, cy, r, z0, z1 } => {
                let mut best: Option<(f64, Vec3)> = None;
                let (qx, qy) = (o.x - cx, o.y - cy);
                let a = d.x * d.x + d.y * d.y;
                if a > 1e-300 {
                    let b = qx * d.x + qy * d.y;
                    let c = qx * qx + qy * qy - r * r;
                    let disc = b * b - a * c;
                    if disc >= 0.0 {
                        let t = (-b - disc.sqrt()) / a;
                        let z = o.z + t * d.z;
                        if t > T_MIN && t < t_max && z >= z0 && z <= z1 {
                            let n = Vec3::new(qx + t * d.x, qy + t * d.y, 0.0) * (1.0 / r);
                            best = Some((t, n));
                        }
                    }
                }
                if d.z < 0.0 && o.z > z1 {
                    let t = (z1 - o.z) / d.z;
                    let (px, py) = (qx + t * d.x, qy + t * d.y);
                    if t > T_MIN && t < best.map_or(t_max, |b| b.0) && px * px + py * py <= r * r {
                        best = Some((t, Vec3::new(0.0, 0.0, 1.0)));
                    }
                }
                best
            }
            Shape::Sphere { center, r } => {
                let q = o - center;
                let a = d.dot(d);
                let b = q.dot(d);
                let c = q.dot(q) - r * r;
                let disc = b * b - a * c;
                if disc < 0.0 {
                    return None;
                }
                let t = (-b - disc.sqrt()) / a;
                if t <= T_MIN || t >= t_max {
                    return None;
                }
                Some((t, (q + d * t) * (1.0 / r)))
            }
        }
    }

    /// Completes a hit: world point, world normal and local coordinates.
    pub(super) fn hit(&self, o: Vec3, d: Vec3, t: f64, ln: Vec3, prim: &Prim) -> Hit {
        let point = o + d * t;
        let (local, normal, half) = match *self {
            Shape::Box {
                center,
                half,
                cos,
                sin,
            } => {
                let q = point - center;
                let local = Vec3::new(cos * q.x + sin * q.y, -sin * q.x + cos * q.y, q.z);
                let normal = Vec3::new(cos * ln.x - sin * ln.y, sin * ln.x + cos * ln.y, ln.z);
                (local, normal, half)
            }
            Shape::Cylinder { cx, cy, .. } => (point - Vec3::new(cx, cy, 0.0), ln, Vec3::default()),
            Shape::Sphere { center, .. } => (point - center, ln, Vec3::default()),
        };
        Hit {
            t,
            point,
            normal,
            local,
            local_normal: ln,
            half,
            mat: prim.mat,
            moving: prim.moving,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_hit_from_outside_reports_entry_face() {
        let b = yaw_box(Vec3::new(10.0, 0.0, 0.0), Vec3::new(1.0, 1.0, 1.0), 0.0);
        let (t, n) = b
            .intersect(Vec3::default(), Vec3::new(1.0, 0.0, 0.0), 100.0)
            .expect("hits");
        assert!((t - 9.0).abs() < 1e-12);
        assert_eq!(n, Vec3::new(-1.0, 0.0, 0.0));
    }

    #[test]
    fn yawed_box_is_rotated() {
        // A thin slab rotated 90° about z becomes a wall across the x axis.
        let b = yaw_box(
            Vec3::new(5.0, 0.0, 0.0),
            Vec3::new(2.0, 0.1, 1.0),
            std::f64::consts::FRAC_PI_2,
        );
        let (t, _) = b
            .intersect(Vec3::default(), Vec3::new(1.0, 0.0, 0.0), 100.0)
            .expect("hits");
        assert!((t - 4.9).abs() < 1e-9, "{t}");
        assert!(b
            .intersect(Vec3::new(0.0, 1.0, 0.0), Vec3::new(1.0, 0.0, 0.0), 100.0)
            .is_some());
        assert!(b
            .intersect(Vec3::new(0.0, 2.5, 0.0), Vec3::new(1.0, 0.0, 0.0), 100.0)
            .is_none());
    }

    #[test]
    fn cylinder_and_sphere_distances() {
        let c = Shape::Cylinder {
            cx: 5.0,
            cy: 0.0,
            r: 1.0,
            z0: 0.0,
            z1: 3.0,
        };
        let (t, _) = c
            .intersect(Vec3::new(0.0, 0.0, 1.0), Vec3::new(1.0, 0.0, 0.0), 100.0)
            .expect("hits");
        assert!((t - 4.0).abs() < 1e-12);
        assert!(c
            .intersect(Vec3::new(0.0, 0.0, 4.0), Vec3::new(1.0, 0.0, 0.0), 100.0)
            .is_none());
        let s = Shape::Sphere {
            center: Vec3::new(0.0, 0.0, 10.0),
            r: 2.0,
        };
        let (t, _) = s
            .intersect(Vec3::default(), Vec3::new(0.0, 0.0, 2.0), 100.0)
            .expect("hits");
        assert!(
            (t - 4.0).abs() < 1e-12,
            "unnormalised direction: t in units of |d|"
        );
    }
}
