//! Rigid motion: axis-angle rotations, 4x4 transforms, their inverse, composition and the
//! chaining of a snippet's consecutive poses.
//!
//! Convention: `target_from_source` maps points of the source camera frame into the target's
//! (`p_target = target_from_source * p_source`).

use burn::tensor::{DType, Device, Tensor};

use super::{tensor_from_f64, ROTATION_EPS};

/// Skew-symmetric matrices `[r]ₓ` `[B,3,3]` of vectors `r [B,3]`.
fn skew(r: Tensor<2>) -> Tensor<3> {
    let b = r.dims()[0];
    let x = r.clone().narrow(1, 0, 1);
    let y = r.clone().narrow(1, 1, 1);
    let z = r.narrow(1, 2, 1);
    let zero = x.zeros_like();
    Tensor::cat(
        vec![
            zero.clone(),
            z.clone().neg(),
            y.clone(),
            z,
            zero.clone(),
            x.clone().neg(),
            y.neg(),
            x,
            zero,
        ],
        1,
    )
    .reshape([b, 3, 3])
}

/// Rotation matrices `[B,3,3]` from axis-angle vectors `[B,3]` (direction = axis, norm = angle
/// in radians, right-handed).
///
/// Rodrigues' formula: `R = I + (sin θ / θ) [r]ₓ + ((1 − cos θ) / θ²) [r]ₓ²` with
/// `θ = sqrt(|r|² + ROTATION_EPS)`; the second coefficient is computed as
/// `½ (sin(θ/2) / (θ/2))²`, which has no cancellation for small angles.
pub fn axis_angle_to_rotation(axis_angle: Tensor<2>) -> Tensor<3> {
    let [b, three] = axis_angle.dims();
    assert_eq!(
        three,
        3,
        "axis_angle must be [B,3], got {:?}",
        axis_angle.dims()
    );
    let theta = axis_angle
        .clone()
        .square()
        .sum_dim(1)
        .add_scalar(ROTATION_EPS)
        .sqrt(); // [B,1]
    let a = theta.clone().sin() / theta.clone();
    let half = theta.mul_scalar(0.5);
    let c = (half.clone().sin() / half).square().mul_scalar(0.5);
    let k = skew(axis_angle);
    let k2 = k.clone().matmul(k.clone());
    let eye = identity3(b, &k.device(), k.dtype());
    eye + k * a.reshape([b, 1, 1]) + k2 * c.reshape([b, 1, 1])
}

fn identity3(batch: usize, device: &Device, dtype: DType) -> Tensor<3> {
    let mut v = Vec::with_capacity(batch * 9);
    for _ in 0..batch {
        v.extend_from_slice(&[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
    }
    tensor_from_f64(v, [batch, 3, 3], device, dtype)
}

/// Rigid transforms `[B,4,4]` from rotations `[B,3,3]` and translations `[B,3]`.
pub fn rigid_transform(rotation: Tensor<3>, translation: Tensor<2>) -> Tensor<3> {
    let b = rotation.dims()[0];
    let top = Tensor::cat(vec![rotation, translation.reshape([b, 3, 1])], 2); // [B,3,4]
    let mut last = Vec::with_capacity(b * 4);
    for _ in 0..b {
        last.extend_from_slice(&[0.0, 0.0, 0.0, 1.0]);
    }
    let bottom = tensor_from_f64(last, [b, 1, 4], &top.device(), top.dtype());
    Tensor::cat(vec![top, bottom], 1)
}

/// 4x4 transforms `[B,4,4]` from 6-vectors `[B,6]`.
///
/// Layout (SfMLearner's order): `(tx, ty, tz, rx, ry, rz)`: translation first, then the
/// axis-angle rotation (SfMLearner uses Euler angles in that slot; monoba uses axis-angle, see
/// [`axis_angle_to_rotation`]). The result is `[R t; 0 1]`: it rotates, then translates. The
/// frames are the caller's: the pose CNN's output for `(frame_a, frame_b)` is read as
/// `b_from_a` (see `nets::PoseNet`).
pub fn pose_vector_to_transform(pose: Tensor<2>) -> Tensor<3> {
    let [_, six] = pose.dims();
    assert_eq!(six, 6, "pose must be [B,6], got {:?}", pose.dims());
    let translation = pose.clone().narrow(1, 0, 3);
    let rotation = axis_angle_to_rotation(pose.narrow(1, 3, 3));
    rigid_transform(rotation, translation)
}

/// Inverts rigid transforms: `a_from_b [B,4,4]` → `b_from_a [B,4,4]` = `[Rᵀ, −Rᵀ t; 0 1]`
/// (exact for rotations, differentiable).
pub fn invert_rigid(a_from_b: Tensor<3>) -> Tensor<3> {
    let b = a_from_b.dims()[0];
    let r = a_from_b.clone().narrow(1, 0, 3).narrow(2, 0, 3);
    let t = a_from_b.narrow(1, 0, 3).narrow(2, 3, 1); // [B,3,1]
    let rt = r.swap_dims(1, 2);
    let t_inv = rt.clone().matmul(t).neg().reshape([b, 3]);
    rigid_transform(rt, t_inv)
}

/// Composes transforms: `c_from_b [B,4,4]` after `b_from_a [B,4,4]` → `c_from_a`.
pub fn compose(c_from_b: Tensor<3>, b_from_a: Tensor<3>) -> Tensor<3> {
    c_from_b.matmul(b_from_a)
}

/// Chains consecutive poses along a snippet.
///
/// `next_from_current[i]` is `T(i+1 ← i)` `[B,4,4]` (frame `i` to frame `i+1`). Returns
/// `T(j ← i)` = `T(j ← j−1) ··· T(i+1 ← i)` for `i < j`, the identity for `i == j`, and the
/// inverse chain [`invert_rigid`]`(T(i ← j))` for `i > j` (backward sequence).
pub fn chain_transforms(next_from_current: &[Tensor<3>], i: usize, j: usize) -> Tensor<3> {
    assert!(
        i <= next_from_current.len() && j <= next_from_current.len(),
        "chain_transforms: frames {i}, {j} outside a snippet of {} frames",
        next_from_current.len() + 1
    );
    if i > j {
        return invert_rigid(chain_transforms(next_from_current, j, i));
    }
    let first = &next_from_current[0];
    let b = first.dims()[0];
    let mut acc = rigid_transform(
        identity3(b, &first.device(), first.dtype()),
        Tensor::zeros([b, 3], (&first.device(), first.dtype())),
    );
    for pose in &next_from_current[i..j] {
        acc = compose(pose.clone(), acc);
    }
    acc
}

/// Applies `target_from_source [B,4,4]` to `points_source [B,3,N]` → `points_target [B,3,N]`.
pub fn transform_points(target_from_source: Tensor<3>, points_source: Tensor<3>) -> Tensor<3> {
    let r = target_from_source.clone().narrow(1, 0, 3).narrow(2, 0, 3);
    let t = target_from_source.narrow(1, 0, 3).narrow(2, 3, 1);
    r.matmul(points_source) + t
}
