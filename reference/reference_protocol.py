#!/usr/bin/env python3
"""A straightforward numpy/OpenCV implementation of the published KITTI Eigen protocol.

This is the reference monoba is checked and benchmarked against. It follows, line for line, the
algorithm of monodepth2's `kitti_utils.generate_depth_map` (velodyne -> depth map, lidar-x depth,
round(u) - 1, the `sub2ind` duplicate rule of its issue #506) and `evaluate_depth.py` (cv2 bilinear
resize of the disparity, 1e-3 < gt < 80, Garg crop, per-image median scaling, clamping, the seven
metrics). Written for monoba from the protocol's description; needs numpy and opencv-python-headless.

Usage:
  reference_protocol.py --kitti-raw DIR --split FILE --pred preds.npy [--out-gt gt.npz] [--repeat N]
Prints one JSON object: per-frame seconds for GT export and evaluation, mean metrics, ratios.
"""
import argparse
import json
import os
import time
from collections import Counter

import cv2
import numpy as np

MIN_DEPTH, MAX_DEPTH = 1e-3, 80.0


def read_calib_file(path):
    data = {}
    with open(path) as f:
        for line in f:
            key, value = line.split(":", 1)
            try:
                data[key] = np.array([float(x) for x in value.split()])
            except ValueError:
                pass
    return data


def load_velodyne_points(filename):
    points = np.fromfile(filename, dtype=np.float32).reshape(-1, 4)
    points[:, 3] = 1.0
    return points


def sub2ind(matrix_size, row_sub, col_sub):
    m, n = matrix_size
    return row_sub * (n - 1) + col_sub - 1


def generate_depth_map(calib_dir, velo_filename, cam=2, vel_depth=True):
    cam2cam = read_calib_file(os.path.join(calib_dir, "calib_cam_to_cam.txt"))
    velo2cam = read_calib_file(os.path.join(calib_dir, "calib_velo_to_cam.txt"))
    velo2cam = np.hstack((velo2cam["R"].reshape(3, 3), velo2cam["T"][..., np.newaxis]))
    velo2cam = np.vstack((velo2cam, np.array([0, 0, 0, 1.0])))
    im_shape = cam2cam["S_rect_02"][::-1].astype(np.int32)
    R_cam2rect = np.eye(4)
    R_cam2rect[:3, :3] = cam2cam["R_rect_00"].reshape(3, 3)
    P_rect = cam2cam["P_rect_0" + str(cam)].reshape(3, 4)
    P_velo2im = np.dot(np.dot(P_rect, R_cam2rect), velo2cam)
    velo = load_velodyne_points(velo_filename)
    velo = velo[velo[:, 0] >= 0, :]
    velo_pts_im = np.dot(P_velo2im, velo.T).T
    velo_pts_im[:, :2] = velo_pts_im[:, :2] / velo_pts_im[:, 2][..., np.newaxis]
    if vel_depth:
        velo_pts_im[:, 2] = velo[:, 0]
    velo_pts_im[:, 0] = np.round(velo_pts_im[:, 0]) - 1
    velo_pts_im[:, 1] = np.round(velo_pts_im[:, 1]) - 1
    val_inds = (velo_pts_im[:, 0] >= 0) & (velo_pts_im[:, 1] >= 0)
    val_inds = val_inds & (velo_pts_im[:, 0] < im_shape[1]) & (velo_pts_im[:, 1] < im_shape[0])
    velo_pts_im = velo_pts_im[val_inds, :]
    depth = np.zeros((im_shape[:2]))
    depth[velo_pts_im[:, 1].astype(int), velo_pts_im[:, 0].astype(int)] = velo_pts_im[:, 2]
    inds = sub2ind(depth.shape, velo_pts_im[:, 1], velo_pts_im[:, 0])
    dupe_inds = [item for item, count in Counter(inds).items() if count > 1]
    for dd in dupe_inds:
        pts = np.where(inds == dd)[0]
        x_loc = int(velo_pts_im[pts[0], 0])
        y_loc = int(velo_pts_im[pts[0], 1])
        depth[y_loc, x_loc] = velo_pts_im[pts, 2].min()
    depth[depth < 0] = 0
    return depth


def compute_errors(gt, pred):
    thresh = np.maximum((gt / pred), (pred / gt))
    a1 = (thresh < 1.25).mean()
    a2 = (thresh < 1.25 ** 2).mean()
    a3 = (thresh < 1.25 ** 3).mean()
    rmse = np.sqrt(((gt - pred) ** 2).mean())
    rmse_log = np.sqrt(((np.log(gt) - np.log(pred)) ** 2).mean())
    abs_rel = np.mean(np.abs(gt - pred) / gt)
    sq_rel = np.mean(((gt - pred) ** 2) / gt)
    return abs_rel, sq_rel, rmse, rmse_log, a1, a2, a3


def evaluate(gt_depths, pred_disps):
    errors, ratios = [], []
    for i in range(pred_disps.shape[0]):
        gt_depth = gt_depths[i]
        gt_height, gt_width = gt_depth.shape[:2]
        pred_disp = cv2.resize(pred_disps[i], (gt_width, gt_height))
        pred_depth = 1 / pred_disp
        mask = np.logical_and(gt_depth > MIN_DEPTH, gt_depth < MAX_DEPTH)
        crop = np.array([0.40810811 * gt_height, 0.99189189 * gt_height,
                         0.03594771 * gt_width, 0.96405229 * gt_width]).astype(np.int32)
        crop_mask = np.zeros(mask.shape)
        crop_mask[crop[0]:crop[1], crop[2]:crop[3]] = 1
        mask = np.logical_and(mask, crop_mask)
        pred_depth = pred_depth[mask]
        gt_depth = gt_depth[mask]
        ratio = np.median(gt_depth) / np.median(pred_depth)
        ratios.append(ratio)
        pred_depth *= ratio
        pred_depth[pred_depth < MIN_DEPTH] = MIN_DEPTH
        pred_depth[pred_depth > MAX_DEPTH] = MAX_DEPTH
        errors.append(compute_errors(gt_depth, pred_depth))
    ratios = np.array(ratios)
    med = np.median(ratios)
    return np.array(errors).mean(0), med, np.std(ratios / med)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--kitti-raw", required=True)
    ap.add_argument("--split", required=True)
    ap.add_argument("--pred", required=True)
    ap.add_argument("--out-gt")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--single-thread", action="store_true", help="cv2.setNumThreads(1), for a like-for-like benchmark")
    a = ap.parse_args()
    if a.single_thread:
        cv2.setNumThreads(1)
    lines = [l.split() for l in open(a.split).read().splitlines() if l.strip()]
    t0 = time.perf_counter()
    for _ in range(a.repeat):
        gt = []
        for folder, frame, _side in lines:
            date = folder.split("/")[0]
            velo = os.path.join(a.kitti_raw, folder, "velodyne_points", "data", "{:010d}.bin".format(int(frame)))
            gt.append(generate_depth_map(os.path.join(a.kitti_raw, date), velo, 2, True).astype(np.float32))
    t1 = time.perf_counter()
    pred = np.load(a.pred)
    for _ in range(a.repeat):
        metrics, med, std = evaluate(gt, pred)
    t2 = time.perf_counter()
    if a.out_gt:
        np.savez_compressed(a.out_gt, data=np.array(gt))
    n = len(lines) * a.repeat
    print(json.dumps({
        "frames": len(lines),
        "gt_seconds_per_frame": (t1 - t0) / n,
        "eval_seconds_per_frame": (t2 - t1) / n,
        "metrics": dict(zip(["abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"], map(float, metrics))),
        "ratio_median": float(med),
        "ratio_std": float(std),
    }))


if __name__ == "__main__":
    main()
