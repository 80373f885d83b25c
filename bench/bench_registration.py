"""Benchmark of 3DTM (grasptrace.registration) against Open3D's robust point-to-plane ICP.

(a) Success rate, final error and time from perturbed starts (rotation <= 30 deg about a random
    axis, translation <= 3 cm in a ball) on synthetic range images (640 x 480, f = 525 px,
    1 mm depth noise, 0.5 % outliers) of a box and a standing cylinder on a table. Both methods
    get the same cropped range points (the table removed), the same model points and the same
    initial poses. Open3D runs twice: with our annealing schedule (one registration_icp call
    per sigma level, Cauchy k = sqrt(2) sigma, correspondence distance 4 sigma), and
    single-scale (k = sqrt(2) sigma_start).
(b) Time of a whole localization (crop, three initial poses, 3DTM) in a 640 x 480 scene
    (307,200 points) with a 5,000-point model, plus the table fit and elevation map.

Run: .venv/bin/python bench/bench_registration.py [--trials N]
Single-threaded (OMP/BLAS threads = 1) to match the "one core" target.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import trimesh  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

from grasptrace.elevation import elevation_map, fit_table_plane  # noqa: E402
from grasptrace.registration import (  # noqa: E402
    RegistrationConfig,
    _crop,
    localize,
    register,
)
from grasptrace.surface import oriented_points_from_mesh  # noqa: E402
from grasptrace.transforms import invert_transform, make_transform, rot_x, rot_y, rot_z  # noqa: E402

try:
    import open3d as o3d  # noqa: E402
except ImportError:  # the column is skipped
    o3d = None

CAMERA = np.array([0.35, -0.45, 0.65])
SUCCESS_MM, SUCCESS_DEG = 5.0, 5.0


def look_at(camera_W, target_W):
    z = target_W - camera_W
    z = z / np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    return make_transform(np.stack([x, np.cross(z, x), z], axis=1), camera_W)


def ray_depth(o, d, tri):
    v0, e1, e2 = tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    tvec = o - v0
    qvec = np.cross(tvec, e1)
    out = np.full(d.shape[0], np.inf)
    for a in range(0, d.shape[0], 2048):
        dd = d[a : a + 2048]
        pvec = np.cross(dd[:, None, :], e2[None])
        det = np.einsum("rfi,fi->rf", pvec, e1)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
            u = np.einsum("rfi,fi->rf", pvec, tvec) * inv
            v = np.einsum("ri,fi->rf", dd, qvec) * inv
            s = np.einsum("fi,fi->f", e2, qvec)[None] * inv
        hit = (np.abs(det) > 1e-14) & (u >= 0) & (v >= 0) & (u + v <= 1) & (s > 1e-9)
        out[a : a + 2048] = np.where(hit, s, np.inf).min(axis=1)
    return out


def render(meshes_W, camera, target, size=(640, 480), f=525.0, noise=0.001, outlier_frac=0.005,
           rng=0):  # fmt: skip
    """World points of a range image of the table z = 0 and meshes; noise along camera z."""
    gen = np.random.default_rng(rng)
    T_W_C = look_at(np.asarray(camera, float), np.asarray(target, float))
    w, h = size
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    d_C = np.stack([(u - w / 2) / f, (v - h / 2) / f, np.ones_like(u)], -1).reshape(-1, 3)
    d_W = d_C @ T_W_C[:3, :3].T
    o = T_W_C[:3, 3]
    with np.errstate(divide="ignore"):
        s = -o[2] / d_W[:, 2]
    depth = np.where(s > 0, s, np.inf)
    uf, vf = u.ravel(), v.ravel()
    for mesh in meshes_W:
        vC = (mesh.vertices - o) @ T_W_C[:3, :3]
        uu, vv = vC[:, 0] / vC[:, 2] * f + w / 2, vC[:, 1] / vC[:, 2] * f + h / 2
        in_u = (uf >= uu.min() - 1) & (uf <= uu.max() + 1)
        cand = np.flatnonzero(in_u & (vf >= vv.min() - 1) & (vf <= vv.max() + 1))
        depth[cand] = np.minimum(depth[cand], ray_depth(o, d_W[cand], mesh.triangles))
    ok = np.isfinite(depth)
    z = depth[ok] + noise * gen.standard_normal(ok.sum())
    pts = o + d_W[ok] * z[:, None]
    n_out = int(outlier_frac * pts.shape[0])
    idx = gen.choice(pts.shape[0], n_out, replace=False)
    pts[idx] += gen.uniform(-0.05, 0.05, (n_out, 3))
    return pts


def posed(mesh, T):
    out = mesh.copy()
    out.apply_transform(T)
    return out


def errors(kind, T_true, T_est):
    """Position error (mm), rotation error (deg) modulo the object's symmetry."""
    dT = invert_transform(T_true) @ T_est
    dp = 1000 * float(np.linalg.norm(dT[:3, 3]))
    if kind == "cylinder":
        c = abs(T_true[:3, 2] @ T_est[:3, 2])
        return dp, float(np.degrees(np.arccos(min(c, 1.0))))
    syms = [np.eye(3), rot_x(np.pi), rot_y(np.pi), rot_z(np.pi)]
    ang = min(Rotation.from_matrix(S.T @ dT[:3, :3]).magnitude() for S in syms)
    return dp, float(np.degrees(ang))


def perturbations(n, rng):
    gen = np.random.default_rng(rng)
    axes = gen.normal(size=(n, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.radians(30.0) * gen.random(n)
    dirs = gen.normal(size=(n, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    shifts = dirs * (0.03 * gen.random(n) ** (1 / 3))[:, None]  # uniform in a 3 cm ball
    return Rotation.from_rotvec(axes * angles[:, None]).as_matrix(), shifts


def o3d_clouds(model, scene):
    """Open3D source (model points) and target (range points, normals toward the camera)."""
    src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.array(model.points)))
    tgt = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.array(scene)))
    tgt.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=0.01, max_nn=30))
    tgt.orient_normals_towards_camera_location(CAMERA)
    return src, tgt


def o3d_icp(src, tgt, T0, cfg, annealed):
    reg = o3d.pipelines.registration
    T = T0.copy()
    sigmas = cfg.sigmas() if annealed else [cfg.sigma_start]
    crit = reg.ICPConvergenceCriteria(max_iteration=cfg.max_iterations_per_level)
    if not annealed:
        crit = reg.ICPConvergenceCriteria(max_iteration=cfg.max_iterations_per_level * cfg.n_levels)
    for sigma in sigmas:
        est = reg.TransformationEstimationPointToPlane(reg.CauchyLoss(k=np.sqrt(2.0) * sigma))
        dist = max(cfg.association_factor * sigma, cfg.min_association_distance)
        T = reg.registration_icp(src, tgt, dist, T, est, crit).transformation
    return np.asarray(T)


def part_a(trials):
    cfg = RegistrationConfig()
    plain = dataclasses.replace(cfg, normal_weight=0.0)
    scenes = {
        "box": (
            trimesh.creation.box((0.10, 0.06, 0.04)),
            make_transform(rot_z(0.4), [0.03, -0.02, 0.02]),
        ),
        "cylinder": (
            trimesh.creation.cylinder(radius=0.03, height=0.12, sections=48),
            make_transform(np.eye(3), [0.02, 0.03, 0.06]),
        ),
    }
    methods = ["3DTM (grasptrace, defaults)", "3DTM, plain closest points (normal_weight=0)"]
    if o3d is not None:
        methods += ["Open3D ICP, annealed Cauchy", "Open3D ICP, single-scale Cauchy"]
    rows = []
    for kind, (mesh, T_true) in scenes.items():
        model = oriented_points_from_mesh(mesh)
        pts = render([posed(mesh, T_true)], CAMERA, T_true[:3, 3] * [1, 1, 0], rng=1)
        plane = fit_table_plane(pts, rng=0)
        centre = T_true[:3, 3] * [1.0, 1.0, 0.0]
        radius = float(np.linalg.norm(model.points - model.points.mean(0), axis=1).max())
        crop = _crop(pts, centre, plane.normal, radius, cfg.crop_margin, plane, 0.004)
        Rs, ts = perturbations(trials, rng=42)
        clouds = o3d_clouds(model, crop) if o3d is not None else None  # normals: not timed
        inits = [
            make_transform(R @ T_true[:3, :3], T_true[:3, 3] + t)
            for R, t in zip(Rs, ts, strict=True)
        ]
        for method in methods:
            errs, times = [], []
            for T0 in inits:
                t0 = time.perf_counter()
                if method.startswith("3DTM (grasptrace"):
                    T = register(model, crop, T0, CAMERA, cfg).T_W_O
                elif method.startswith("3DTM"):
                    T = register(model, crop, T0, CAMERA, plain).T_W_O
                else:
                    T = o3d_icp(*clouds, T0, cfg, annealed="annealed" in method)
                times.append(time.perf_counter() - t0)
                errs.append(errors(kind, T_true, T))
            errs = np.array(errs)
            ok = (errs[:, 0] <= SUCCESS_MM) & (errs[:, 1] <= SUCCESS_DEG)
            p95 = np.percentile(errs, 95, axis=0)
            rows.append(
                (
                    kind,
                    method,
                    f"{ok.mean():.0%} ({ok.sum()}/{len(ok)})",
                    f"{np.median(errs[ok, 0]):.2f}" if ok.any() else "-",
                    f"{np.median(errs[ok, 1]):.2f}" if ok.any() else "-",
                    f"{p95[0]:.2f} / {p95[1]:.2f}",
                    f"{1000 * np.median(times):.1f}",
                )
            )
            print(" | ".join(rows[-1]), flush=True)
        print(f"  ({kind}: model {len(model)} points, cropped scene {len(crop)} points)")
    return rows, methods


def part_b(repeats):
    mesh = trimesh.creation.box((0.20, 0.12, 0.08))
    model = oriented_points_from_mesh(mesh, spacing=0.0034)
    T_true = make_transform(rot_z(0.3), [0.0, 0.0, 0.04])
    # camera high enough that the table fills the image: every pixel gives a point
    cam = np.array([0.3, -0.4, 0.9])
    pts = render([posed(mesh, T_true)], cam, np.zeros(3), rng=3)
    t0 = time.perf_counter()
    plane = fit_table_plane(pts, rng=0)
    t_plane = time.perf_counter() - t0
    t0 = time.perf_counter()
    elevation_map(pts, plane, cell=0.003)
    t_emap = time.perf_counter() - t0
    gross = np.array([0.015, -0.01, 0.0])  # 1.8 cm off the true centre
    times, res = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = localize(model, pts, gross, cam, plane)
        times.append(time.perf_counter() - t0)
    dp, da = errors("box", T_true, res.T_W_O)
    # register() on the whole, uncropped scene from a 20 deg / 2 cm perturbed start
    T0 = make_transform(rot_x(np.radians(12)) @ rot_z(np.radians(16)) @ T_true[:3, :3],
                        T_true[:3, 3] + [0.012, -0.012, 0.01])  # fmt: skip
    times_full, res_full = [], None
    plain = RegistrationConfig(normal_weight=0.0)
    t0 = time.perf_counter()
    res_plain = register(model, pts, T0, cam, plain)
    t_plain = time.perf_counter() - t0
    for _ in range(repeats):
        t0 = time.perf_counter()
        res_full = register(model, pts, T0, cam)
        times_full.append(time.perf_counter() - t0)
    dpf, daf = errors("box", T_true, res_full.T_W_O)
    return {
        "scene points": len(pts),
        "model points": len(model),
        "fit_table_plane s": round(t_plane, 4),
        "elevation_map (3 mm) s": round(t_emap, 4),
        "localize (3 poses) median s": round(float(np.median(times)), 4),
        "localize min s": round(float(np.min(times)), 4),
        "localize iterations (chosen fit)": res.iterations,
        "localize error mm / deg": (round(dp, 3), round(da, 3)),
        "localize converged, rms mm, inlier fraction": (
            res.converged,
            round(1000 * res.rms, 3),
            round(res.inlier_fraction, 3),
        ),
        "register uncropped scene (1 pose) median s": round(float(np.median(times_full)), 4),
        "register uncropped iterations": res_full.iterations,
        "register uncropped, normal_weight=0, s": round(t_plain, 4),
        "register uncropped, normal_weight=0, error mm / deg": tuple(
            round(x, 3) for x in errors("box", T_true, res_plain.T_W_O)
        ),
        "register uncropped error mm / deg": (round(dpf, 3), round(daf, 3)),
    }


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=50)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    if o3d is None:
        print("open3d is not installed for this Python: its columns are skipped")
    else:
        print(f"open3d {o3d.__version__}")
    print(
        "(a) object | method | success (<= 5 mm and <= 5 deg) | median pos err mm (successes) | "
        "median rot err deg (successes) | 95th pct err mm / deg (all) | median ms"
    )
    part_a(args.trials)
    print("(b) 640x480 scene, 5,000-point model, localize() with three initial poses")
    for k, v in part_b(args.repeats).items():
        print(f"  {k}: {v}")


if __name__ == "__main__":
    main()
