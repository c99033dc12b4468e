#!/usr/bin/env python3
"""Benchmark peer X-ray projectors on cases written by fvr.

    peers.py CASE_DIR [CASE_DIR...] [--threads N] [--repeats R] [--json OUT]

Each CASE_DIR holds a case.json (see README.md for the format), the sampled
volume and the closed-form reference projection of the analytic phantom.
For every peer that is installed, the same parallel projection (same
volume, view and image grid) is computed, timed (median of --repeats runs
after one warm-up, one-time setup excluded where the tool allows) and
compared with the reference.  A peer that is not installed, or that cannot
do the case's geometry, is listed with the reason.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import dataclasses
from dataclasses import dataclass, field
from importlib import metadata

import numpy as np

# A peer whose image is further than this from the reference (relative RMSE)
# is flagged: it is then most likely set up wrongly, not merely inaccurate.
MISMATCH_RELATIVE_RMSE = 0.05
# testing aid: evaluate torch-fourier-slice's image at the pixel centres even when p == s
FORCE_TFS_RESAMPLE = os.environ.get("PEERS_FORCE_TFS_RESAMPLE") == "1"


# --------------------------------------------------------------------------
# Case geometry
# --------------------------------------------------------------------------


@dataclass
class Case:
    path: str
    name: str
    vol: np.ndarray  # float32 (nz, ny, nx)
    spacing: np.ndarray  # (sx, sy, sz)
    d: np.ndarray  # ray direction (unit)
    right: np.ndarray
    up: np.ndarray
    W: int
    H: int
    p: float
    ref: np.ndarray | None  # float32 (H, W)
    threads: int
    fvr: list = field(default_factory=list)
    # The batch rows: views as (direction, right, up), their closed-form
    # projections (B, H, W) and fvr's batch figures.
    batch_views: list = field(default_factory=list)
    batch_ref: np.ndarray | None = None
    fvr_batch: list = field(default_factory=list)

    @property
    def shape_xyz(self) -> np.ndarray:
        nz, ny, nx = self.vol.shape
        return np.array([nx, ny, nz])

    @property
    def origin(self) -> np.ndarray:
        """World position of sample (0, 0, 0)."""
        return -(self.shape_xyz - 1) / 2.0 * self.spacing

    @property
    def half_diagonal(self) -> float:
        return float(np.linalg.norm(self.shape_xyz * self.spacing / 2.0))

    @property
    def handedness(self) -> float:
        """-1 when right x up = -direction, +1 when right x up = +direction."""
        return float(np.sign(np.dot(np.cross(self.right, self.up), self.d)))

    def pixel_points(self) -> np.ndarray:
        """(H, W, 3) world points the pixel rays pass through."""
        c = (np.arange(self.W) - (self.W - 1) / 2.0) * self.p
        r = ((self.H - 1) / 2.0 - np.arange(self.H)) * self.p
        return c[None, :, None] * self.right + r[:, None, None] * self.up


def _frame(view: dict, where: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    d = np.asarray(view["direction"], float)
    right = np.asarray(view["right"], float)
    up = np.asarray(view["up"], float)
    for v in (d, right, up):
        v /= np.linalg.norm(v)
    gram = np.array([[a @ b for b in (d, right, up)] for a in (d, right, up)])
    if np.abs(gram - np.eye(3)).max() > 1e-5:
        raise ValueError(f"{where}: view vectors are not orthonormal")
    return d, right, up


def load_case(path: str) -> Case:
    with open(os.path.join(path, "case.json")) as f:
        c = json.load(f)
    vol = np.load(os.path.join(path, c["volume"])).astype(np.float32, copy=False)
    vol = np.ascontiguousarray(vol)
    d, right, up = _frame(c["view"], path)
    ref = None
    if c.get("reference"):
        ref = np.load(os.path.join(path, c["reference"])).astype(np.float32)
    img = c["image"]
    case = Case(
        path=path,
        name=c.get("name", os.path.basename(path.rstrip("/"))),
        vol=vol,
        spacing=np.asarray(c["spacing"], float),
        d=d,
        right=right,
        up=up,
        W=int(img["width"]),
        H=int(img["height"]),
        p=float(img["pixel_size"]),
        ref=ref,
        threads=int(c.get("threads", 1)),
        fvr=list(c.get("fvr", [])),
    )
    if ref is not None and ref.shape != (case.H, case.W):
        raise ValueError(f"{path}: reference shape {ref.shape} != (H, W) = {(case.H, case.W)}")
    batch = c.get("batch")
    if batch:
        case.batch_views = [_frame(v, f"{path} batch view {i}") for i, v in enumerate(batch["views"])]
        case.batch_ref = np.load(os.path.join(path, batch["reference"])).astype(np.float32)
        case.fvr_batch = list(batch.get("fvr", []))
        want = (len(case.batch_views), case.H, case.W)
        if case.batch_ref.shape != want:
            raise ValueError(f"{path}: batch reference shape {case.batch_ref.shape} != (B, H, W) = {want}")
    return case


def view_case(case: Case, i: int) -> Case:
    """The case seen along batch view i (its reference that view's)."""
    d, right, up = case.batch_views[i]
    return dataclasses.replace(case, d=d, right=right, up=up, ref=case.batch_ref[i])


# --------------------------------------------------------------------------
# Results
# --------------------------------------------------------------------------


@dataclass
class Result:
    tool: str
    version: str = ""
    threads: int | None = None
    times_ms: list = field(default_factory=list)
    image: np.ndarray | None = None
    notes: list = field(default_factory=list)
    status: str = "ok"  # ok | skipped | failed | time-only
    setup_ms: float | None = None
    time_kind: str = "wall"  # what the time covers
    rmse_over_peak: float | None = None
    relative_rmse: float | None = None

    @property
    def median_ms(self) -> float | None:
        return statistics.median(self.times_ms) if self.times_ms else None


def skipped(tool: str, why: str, version: str = "") -> Result:
    return Result(tool=tool, version=version, status="skipped", notes=[why])


def errors(a: np.ndarray, ref: np.ndarray) -> tuple[float, float]:
    a = a.astype(np.float64)
    ref = ref.astype(np.float64)
    rmse = math.sqrt(float(np.mean((a - ref) ** 2)))
    return rmse / float(np.max(np.abs(ref))), rmse / math.sqrt(float(np.mean(ref**2)))


def per_view_errors(case: Case, stack: np.ndarray, ref: np.ndarray) -> str:
    """Each view's relative RMSE in a batch, and the worst view's direction:
    an error the stack's figure averages over can sit in one view (a ray
    along a voxel plane, say)."""
    rel = [errors(a, b)[1] for a, b in zip(stack, ref)]
    worst = int(np.argmax(rel))
    d = ", ".join(f"{x:.4f}" for x in case.batch_views[worst][0])
    each = ", ".join(f"{x:.2g}" for x in rel)
    return f"relative_rmse per view: {each}; worst view {worst}, direction [{d}]"


def orientation_hint(a: np.ndarray, ref: np.ndarray) -> str:
    """Error of the flipped/transposed variants of a mismatching image: a much
    better variant points at an orientation mistake in the peer's set-up."""
    variants = {"as is": a, "flip rows": a[::-1], "flip cols": a[:, ::-1], "rot180": a[::-1, ::-1]}
    if a.shape[0] == a.shape[1]:
        variants.update({"transpose": a.T, "transpose+flip rows": a.T[::-1], "transpose+flip cols": a.T[:, ::-1],
                         "anti-transpose": a.T[::-1, ::-1]})  # fmt: skip
    errs = {k: errors(v, ref)[1] for k, v in variants.items()}
    best = min(errs, key=errs.get)
    scale = float((a.astype(np.float64) * ref).sum() / max((a.astype(np.float64) ** 2).sum(), 1e-300))
    return f"best variant '{best}' relative_rmse {errs[best]:.2g}; least-squares scale to ref {scale:.4g}"


def timed(fn, repeats: int) -> tuple[list, object]:
    """One warm-up call, then `repeats` timed calls; returns (times_ms, last output)."""
    out = fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return times, out


def pkg_version(name: str) -> str:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return ""


# --------------------------------------------------------------------------
# Peer 1: RTK Joseph forward projector (itk-rtk)
# --------------------------------------------------------------------------


def _rtk_angles(M: np.ndarray) -> tuple[float, float, float]:
    """Gantry, out-of-plane and in-plane angles (degrees) of RTK's rotation
    M_R = Rz(-inplane) Rx(-outofplane) Ry(-gantry), whose rows are the
    detector's u, v axes and the source direction (rays travel along -row 2)."""
    b = math.asin(max(-1.0, min(1.0, M[2, 1])))
    if abs(math.cos(b)) > 1e-9:
        c = math.atan2(-M[2, 0], M[2, 2])
        a = math.atan2(-M[0, 1], M[1, 1])
    else:  # gimbal lock: rays along +-y
        c = 0.0
        a = math.atan2(M[1, 0], M[0, 0])

    def rz(t):
        return np.array([[math.cos(t), -math.sin(t), 0], [math.sin(t), math.cos(t), 0], [0, 0, 1]])

    def rx(t):
        return np.array([[1, 0, 0], [0, math.cos(t), -math.sin(t)], [0, math.sin(t), math.cos(t)]])

    def ry(t):
        return np.array([[math.cos(t), 0, math.sin(t)], [0, 1, 0], [-math.sin(t), 0, math.cos(t)]])

    if np.abs(rz(a) @ rx(b) @ ry(c) - M).max() > 1e-9:
        raise RuntimeError("RTK Euler decomposition failed")
    return math.degrees(-c), math.degrees(-b), math.degrees(-a)


def peer_rtk(case: Case, threads: int, repeats: int) -> list[Result]:
    tool = "RTK JosephForwardProjectionImageFilter"
    try:
        import itk
        from itk import RTK as rtk
    except Exception as e:  # noqa: BLE001
        return [skipped(tool, f"itk-rtk not importable: {e}")]
    version = f"itk-rtk {pkg_version('itk-rtk')} (ITK {itk.Version.GetITKVersion()})"
    itk.MultiThreaderBase.SetGlobalMaximumNumberOfThreads(max(threads, 1))
    itk.MultiThreaderBase.SetGlobalDefaultNumberOfThreads(threads)
    ImageType = itk.Image[itk.F, 3]
    # ITK loads its wrapped modules lazily: do that before timing the setup.
    FPType = rtk.JosephForwardProjectionImageFilter[ImageType, ImageType]
    rtk.ThreeDCircularProjectionGeometry.New()
    itk.image_from_array(np.zeros((2, 2, 2), np.float32))

    t0 = time.perf_counter()
    vol = itk.image_from_array(case.vol)
    vol.SetSpacing(case.spacing.tolist())
    vol.SetOrigin(case.origin.tolist())

    # RTK's detector frame (u, v, w) is right-handed with rays along -w.
    flip_cols = case.handedness > 0
    u = -case.right if flip_cols else case.right
    M = np.stack([u, case.up, -case.d])
    gantry, oop, inplane = _rtk_angles(M)
    geometry = rtk.ThreeDCircularProjectionGeometry.New()
    sid = 2.0 * case.half_diagonal + 10.0  # source plane outside the volume
    # SourceToDetectorDistance = 0 selects RTK's parallel geometry.
    geometry.AddProjection(sid, 0.0, gantry, 0.0, 0.0, oop, inplane)

    proj = itk.image_from_array(np.zeros((1, case.H, case.W), np.float32))
    proj.SetSpacing([case.p, case.p, 1.0])
    proj.SetOrigin([-(case.W - 1) / 2.0 * case.p, -(case.H - 1) / 2.0 * case.p, 0.0])

    fp = FPType.New()
    fp.SetInput(0, proj)
    fp.SetInput(1, vol)
    fp.SetGeometry(geometry)
    fp.InPlaceOff()
    fp.SetNumberOfWorkUnits(threads)
    setup_ms = (time.perf_counter() - t0) * 1e3

    def run():
        fp.Modified()
        fp.Update()
        return fp.GetOutput()

    times, out = timed(run, repeats)
    img = itk.array_from_image(out)[0, ::-1, :]  # RTK's v axis points up: row 0 is the bottom
    if flip_cols:
        img = img[:, ::-1]
    r = Result(tool=tool, version=version, threads=threads, times_ms=times, image=np.ascontiguousarray(img),
               setup_ms=setup_ms, time_kind="Update() of the filter (volume and geometry built beforehand)")
    r.notes.append(
        f"parallel geometry (SDD=0), gantry {gantry:.3f} deg, out-of-plane {oop:.3f} deg, in-plane {inplane:.3f} deg"
    )
    return [r]


# --------------------------------------------------------------------------
# Peer 2: plastimatch drr
# --------------------------------------------------------------------------


def write_mha(path: str, case: Case) -> None:
    nx, ny, nz = case.shape_xyz
    hdr = (
        "ObjectType = Image\nNDims = 3\nBinaryData = True\nBinaryDataByteOrderMSB = False\n"
        "CompressedData = False\nTransformMatrix = 1 0 0 0 1 0 0 0 1\n"
        f"Offset = {' '.join(repr(float(v)) for v in case.origin)}\nCenterOfRotation = 0 0 0\n"
        f"ElementSpacing = {' '.join(repr(float(v)) for v in case.spacing)}\n"
        f"DimSize = {nx} {ny} {nz}\nElementType = MET_FLOAT\nElementDataFile = LOCAL\n"
    )
    with open(path, "wb") as f:
        f.write(hdr.encode())
        f.write(case.vol.astype("<f4").tobytes())


def peer_plastimatch(case: Case, threads: int, repeats: int) -> list[Result]:
    exe = shutil.which("plastimatch")
    if not exe:
        return [skipped("plastimatch drr", "plastimatch not installed (apt-get install plastimatch)")]
    try:
        v = subprocess.run([exe, "--version"], capture_output=True, text=True, timeout=60).stdout
        version = "plastimatch " + (re.search(r"version\s+(\S+)", v).group(1) if "version" in v else v.strip())
    except Exception:  # noqa: BLE001
        version = "plastimatch ?"
    results = []
    with tempfile.TemporaryDirectory(prefix="peers-plm-") as tmp:
        mha = os.path.join(tmp, "volume.mha")
        write_mha(mha, case)
        # A far point source approximates the parallel rays.  plastimatch reads
        # --sad/--sid as float32: use the rounded values for the magnification.
        # (At 1e7 mm plastimatch 1.9.4 returns an all-zero image.)
        sad = np.float32(1e6)
        sid = np.float32(float(sad) + case.half_diagonal + 10.0)
        mag = float(sid) / float(sad)
        nrm = -case.d  # plastimatch's source sits at isocenter + sad * nrm
        # plastimatch's column axis is vup x nrm.
        flip_cols = np.dot(np.cross(case.up, nrm), case.right) < 0
        env = dict(os.environ, OMP_NUM_THREADS=str(threads))
        for algo in ("exact", "uniform"):
            tool = f"plastimatch drr -i {algo}"
            out_prefix = os.path.join(tmp, f"{algo}_")
            cmd = [
                exe, "drr", "-I", mha, "-O", out_prefix, "-t", "raw", "-P", "none", "-i", algo,
                "--sad", repr(float(sad)), "--sid", repr(float(sid)),
                # plastimatch 1.9.4 documents these as "row col" but reads them as
                # "col row" (checked on a non-square image); the raw output is H x W.
                "-r", f"{case.W} {case.H}",
                "-z", f"{case.W * case.p * mag!r} {case.H * case.p * mag!r}",
                "-c", f"{(case.W - 1) / 2.0!r} {(case.H - 1) / 2.0!r}",
                "--nrm", " ".join(repr(float(x)) for x in nrm),
                "--vup", " ".join(repr(float(x)) for x in case.up),
            ]  # fmt: skip
            comp, walls = [], []
            try:
                for i in range(repeats + 1):
                    t0 = time.perf_counter()
                    pr = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=3600)
                    wall = (time.perf_counter() - t0) * 1e3
                    if pr.returncode != 0:
                        raise RuntimeError(f"exit {pr.returncode}: {(pr.stdout + pr.stderr)[-500:]}")
                    total = float(re.search(r"Total time:\s*([0-9.eE+-]+)", pr.stdout).group(1))
                    io = float(re.search(r"I/O time:\s*([0-9.eE+-]+)", pr.stdout).group(1))
                    if i > 0:
                        comp.append((total - io) * 1e3)
                        walls.append(wall)
            except Exception as e:  # noqa: BLE001
                results.append(Result(tool=tool, version=version, status="failed", notes=[str(e)]))
                continue
            img = np.fromfile(out_prefix + "0000.raw", dtype="<f4").reshape(case.H, case.W)
            img = img * 10.0  # plastimatch divides its mm line integrals by 10 ("mm to cm")
            if flip_cols:
                img = img[:, ::-1]
            r = Result(tool=tool, version=version, threads=threads, times_ms=comp, image=np.ascontiguousarray(img),
                       time_kind="plastimatch's printed 'Total time' minus its printed output 'I/O time' "
                                 "(excludes process start and reading the volume)")  # fmt: skip
            r.notes.append(
                f"point source at {float(sad):.0e} mm (near-parallel); whole command median "
                f"{statistics.median(walls):.1f} ms incl. start-up and reading the .mha; output x10 (mm->cm)"
            )
            results.append(r)
    return results


# --------------------------------------------------------------------------
# Peer 3: ASTRA (CPU: 2D only), slice by slice
# --------------------------------------------------------------------------


def _astra_worker(conn, work, idx, wk):
    while True:
        msg = conn.recv()
        if msg is None:
            return
        try:
            work(idx, wk)
            conn.send(True)
        except Exception as e:  # noqa: BLE001
            conn.send(repr(e))


def peer_astra(case: Case, threads: int, repeats: int) -> list[Result]:
    try:
        import astra
    except Exception as e:  # noqa: BLE001
        return [skipped("ASTRA (CPU, 2D)", f"astra-toolbox not importable: {e}")]
    version = f"astra-toolbox {astra.__version__}"
    try:
        astra.log.setOutputScreen(astra.log.STDERR, astra.log.ERROR)
    except Exception:  # noqa: BLE001
        pass

    # Exact if the rays lie in planes perpendicular to a volume axis `a` and
    # one image axis runs along `a`: then the 3D projection is a stack of 2D
    # parallel projections of the slices along `a`.
    tol = 1e-6
    plan = None
    for a in range(3):
        if abs(case.d[a]) < tol:
            if abs(abs(case.up[a]) - 1) < tol:
                plan = ("exact", a, "up")
            elif abs(abs(case.right[a]) - 1) < tol:
                plan = ("exact", a, "right")
            if plan:
                break
    if plan is None:
        # Oblique view: time an axis-aligned stand-in (nearest axis to the view
        # direction, same image size), report no error.
        adir = int(np.argmax(np.abs(case.d)))
        d = np.zeros(3)
        d[adir] = np.sign(case.d[adir])
        others = [i for i in range(3) if i != adir]
        a = max(others, key=lambda i: abs(case.up[i]))
        t_ax = [i for i in others if i != a][0]
        up = np.zeros(3)
        up[a] = 1.0
        right = np.zeros(3)
        right[t_ax] = 1.0
        plan = ("standin", a, "up")
    else:
        d, up, right = case.d, case.up, case.right
    mode, a, along = plan

    names = "xyz"
    inplane = [i for i in range(3) if i != a]  # ASTRA x <- inplane[0], y <- inplane[1]
    i1, i2 = inplane
    s = case.spacing
    n = case.shape_xyz
    iso = abs(s[i1] - s[i2]) <= 1e-9 * max(s[i1], s[i2])
    # ASTRA's CPU line/linear kernels assume square pixels; the strip kernel does not.
    kernels = ["linear", "line"] if iso else ["strip"]

    # slice stack (n_a, rows = i2, cols = i1), ASTRA row 0 at max y
    axis_np = {0: 2, 1: 1, 2: 0}  # world axis -> numpy axis of (nz, ny, nx)
    stack = np.moveaxis(case.vol, [axis_np[a], axis_np[i2], axis_np[i1]], [0, 1, 2])
    stack = np.ascontiguousarray(stack[:, ::-1, :], dtype=np.float32)
    t = right if along == "up" else up  # in-plane detector axis
    ndet = case.W if along == "up" else case.H
    tvec = t if along == "up" else -t  # image rows run down the up axis
    vg = astra.create_vol_geom(
        int(n[i2]), int(n[i1]), -n[i1] * s[i1] / 2, n[i1] * s[i1] / 2, -n[i2] * s[i2] / 2, n[i2] * s[i2] / 2
    )
    V = np.array([[d[i1], d[i2], 0.0, 0.0, tvec[i1] * case.p, tvec[i2] * case.p]])
    pg = astra.create_proj_geom("parallel_vec", ndet, V)

    # coordinates along `a` of the image lines, and linear interpolation weights
    if along == "up":
        coord = ((case.H - 1) / 2.0 - np.arange(case.H)) * case.p * up[a]
    else:
        coord = (np.arange(case.W) - (case.W - 1) / 2.0) * case.p * right[a]
    f = coord / s[a] + (n[a] - 1) / 2.0
    k0 = np.floor(f).astype(int)
    w = (f - k0).astype(np.float32)
    # padded index: row 0 and row n_a+1 of the padded sinogram are zeros
    k0p = np.clip(k0 + 1, 0, n[a] + 1)
    k1p = np.clip(k0 + 2, 0, n[a] + 1)
    chunks = [c for c in np.array_split(np.arange(n[a]), max(threads, 1)) if len(c)]

    results = []
    # astra.algorithm.run holds the GIL, so Python threads do not run in
    # parallel: with N > 1 threads, N forked worker processes each own an
    # ASTRA algorithm and a share of the slices and write their sinogram
    # lines into shared memory (the parent only signals and waits).
    import multiprocessing as mp

    for kern in kernels:
        tool = f"ASTRA CPU 2D parallel '{kern}', slice by slice"
        objs, procs, conns = [], [], []
        try:
            pid = astra.create_projector(kern, pg, vg)
            workers = []
            for _ in chunks:
                vid = astra.data2d.create("-vol", vg, 0.0)
                sid_ = astra.data2d.create("-sino", pg, 0.0)
                cfg = astra.astra_dict("FP")
                cfg["ProjectorId"] = pid
                cfg["VolumeDataId"] = vid
                cfg["ProjectionDataId"] = sid_
                alg = astra.algorithm.create(cfg)
                workers.append((vid, sid_, alg))
                objs.append((vid, sid_, alg))
            shared = mp.RawArray("f", int((n[a] + 2) * ndet))
            sino = np.frombuffer(shared, np.float32).reshape(n[a] + 2, ndet)
            sino[:] = 0.0

            def work(idx, wk):
                vid, sid_, alg = wk
                for k in idx:
                    astra.data2d.store(vid, stack[k])
                    astra.algorithm.run(alg)
                    sino[k + 1] = astra.data2d.get_shared(sid_)[0]

            if len(chunks) > 1:
                ctx = mp.get_context("fork")
                for idx, wk in zip(chunks, workers):
                    parent, child = ctx.Pipe()
                    pr = ctx.Process(target=_astra_worker, args=(child, work, idx, wk), daemon=True)
                    pr.start()
                    procs.append(pr)
                    conns.append(parent)

                def project_all():
                    for c in conns:
                        c.send(True)
                    for c in conns:
                        if c.recv() is not True:
                            raise RuntimeError("ASTRA worker failed")
            else:

                def project_all():
                    work(chunks[0], workers[0])

            def run():
                project_all()
                lines = (1 - w)[:, None] * sino[k0p] + w[:, None] * sino[k1p]
                return lines if along == "up" else lines.T

            times, img = timed(run, repeats)
        except Exception as e:  # noqa: BLE001
            results.append(Result(tool=tool, version=version, status="failed", notes=[repr(e)]))
            continue
        finally:
            for c in conns:
                c.send(None)
            for pr in procs:
                pr.join(timeout=30)
            for vid, sid_, alg in objs:
                astra.algorithm.delete(alg)
                astra.data2d.delete([vid, sid_])
        r = Result(tool=tool, version=version, threads=len(chunks), times_ms=times,
                   time_kind="all slices projected (store, FP, read back) + linear interpolation "
                             "between slices; objects created beforehand")  # fmt: skip
        r.notes.append(
            f"{n[a]} slices along {names[a]}; "
            + (f"{len(chunks)} worker processes, one ASTRA algorithm each" if len(chunks) > 1 else "one process")
        )
        if mode == "exact":
            r.image = np.ascontiguousarray(img)
            r.notes.append("case view lies in the slice planes: same view as the case")
        else:
            r.status = "time-only"
            r.notes.append(
                "2D only: the case's oblique 3D view is not possible; timed an AXIS-ALIGNED stand-in view "
                f"(rays along {'+' if d[np.argmax(np.abs(d))] > 0 else '-'}{names[int(np.argmax(np.abs(d)))]}, "
                f"same {case.W}x{case.H} image) with no reference, so no error figure"
            )
        results.append(r)
    return results


# --------------------------------------------------------------------------
# Peer 4: DiffDRR (PyTorch Siddon)
# --------------------------------------------------------------------------


def _diffdrr_drr(case: Case, renderer: str):
    """DiffDRR's renderer on the case's raw volume, and the render keywords."""
    import torch
    import torchio
    from diffdrr.data import read
    from diffdrr.drr import DRR

    vt = torch.from_numpy(np.ascontiguousarray(case.vol.transpose(2, 1, 0)))[None]  # (1, nx, ny, nz)
    affine = np.diag(np.r_[case.spacing, 1.0])
    affine[:3, 3] = case.origin
    subject = read(torchio.ScalarImage(tensor=vt, affine=affine), orientation=None, center_volume=False)
    # DiffDRR maps CT numbers to a normalised density; keep the raw values instead.
    subject["density"] = torchio.ScalarImage(tensor=vt, affine=affine)
    kwargs = {}
    if renderer == "trilinear":
        # samples along each ray: about two per voxel across the volume
        kwargs["n_points"] = int(2 * max(case.shape_xyz) * math.sqrt(3))
    drr = DRR(subject, sdd=1000.0, height=case.H, width=case.W, delx=case.p, renderer=renderer)
    # torchio's Subject keeps its own attributes: make sure the buffer
    # DiffDRR renders is the raw volume, not the normalised density.
    drr.density = vt[0].clone()
    if not torch.equal(drr.density, vt[0]):
        raise RuntimeError("could not give DiffDRR the raw volume")
    return drr, kwargs


def _diffdrr_rays(case: Case) -> tuple[np.ndarray, np.ndarray]:
    """Exact parallel rays as DRR.render takes them: world-space source and
    target points, (H*W, 3) each, one pair per pixel."""
    L = case.half_diagonal + 10.0
    P = case.pixel_points().reshape(-1, 3)
    return P - L * case.d, P + L * case.d


def _diffdrr_renders(case: Case, threads: int, repeats: int, views: list[Case], batch: str) -> list[Result]:
    """DiffDRR's siddon and trilinear renderers on `case`'s volume, each
    given the rays of every view in `views` in one DRR.render call, batch
    dimension first (the way its users render a batch of poses); `batch`
    names the batch in the rows' tool ("" for one view)."""
    try:
        import torch
        import torchio  # noqa: F401
        from diffdrr.drr import DRR  # noqa: F401
    except Exception as e:  # noqa: BLE001
        return [skipped(f"DiffDRR{batch}", f"diffdrr not importable: {e}")]
    torch.set_num_threads(threads)
    version = f"diffdrr {pkg_version('diffdrr')} (torch {torch.__version__})"
    B = len(views)
    results = []
    for renderer in ("siddon", "trilinear"):
        tool = f"DiffDRR renderer='{renderer}'{batch}"
        try:
            t0 = time.perf_counter()
            drr, kwargs = _diffdrr_drr(case, renderer)
            rays = [_diffdrr_rays(v) for v in views]
            source = torch.as_tensor(np.stack([a for a, _ in rays]), dtype=torch.float32)  # (B, H*W, 3)
            target = torch.as_tensor(np.stack([b for _, b in rays]), dtype=torch.float32)
            setup_ms = (time.perf_counter() - t0) * 1e3

            def run():
                with torch.no_grad():
                    return drr.render(drr.density, source, target, **kwargs)

            times, out = timed(run, repeats)
            img = out.reshape(B, case.H, case.W).numpy().astype(np.float32)
        except Exception as e:  # noqa: BLE001
            results.append(Result(tool=tool, version=version, status="failed", notes=[repr(e)]))
            continue
        if B == 1:
            img, kind = img[0], "DRR.render on prepared rays (torch.no_grad)"
        else:
            kind = f"one DRR.render of {B} views' rays (torch.no_grad)"
        r = Result(tool=tool, version=version, threads=threads, times_ms=times, image=img, setup_ms=setup_ms,
                   time_kind=kind)  # fmt: skip
        if B == 1:
            r.notes.append("exact parallel rays passed to DRR.render (no pinhole detector)")
        if renderer == "trilinear":
            r.notes.append(f"n_points={kwargs['n_points']} per ray")
        results.append(r)
    return results


def peer_diffdrr(case: Case, threads: int, repeats: int) -> list[Result]:
    return _diffdrr_renders(case, threads, repeats, [case], "")


# --------------------------------------------------------------------------
# Peer 5: torch-fourier-slice (cryo-EM Fourier slice projector)
# --------------------------------------------------------------------------


def _fourier_shift_crop(img: np.ndarray, centre_rc, shift_rc, H: int, W: int) -> np.ndarray:
    """Sample img at (r + cr + dr, c + cc + dc) for r < H, c < W where (cr, cc)
    are integers: zero-pad, shift by the fractional part in Fourier space, crop."""
    pad = 4 + max(H, W)
    big = np.pad(img.astype(np.float64), pad)
    dr, dc = shift_rc
    ir, ic = math.floor(dr), math.floor(dc)
    fr, fc = dr - ir, dc - ic
    ky = np.fft.fftfreq(big.shape[0])[:, None]
    kx = np.fft.rfftfreq(big.shape[1])[None, :]
    big = np.fft.irfft2(np.fft.rfft2(big) * np.exp(2j * np.pi * (ky * fr + kx * fc)), s=big.shape)
    r0 = centre_rc[0] + ir + pad
    c0 = centre_rc[1] + ic + pad
    return big[r0 : r0 + H, c0 : c0 + W].astype(np.float32)


def _tfs_cube(case: Case) -> tuple[np.ndarray, int, np.ndarray, list]:
    """The volume as the cube torch-fourier-slice needs: (cube, n, padding
    before per world axis (x, y, z), notes)."""
    n = int(case.shape_xyz.max())
    vol = case.vol
    pre = np.zeros(3, int)
    notes = []
    if len(set(vol.shape)) != 1:
        # not cubic: zero-pad to a cube (exact: the added voxels are empty)
        padw = []
        for ax_np, m in enumerate(vol.shape):
            before = (n - m) // 2
            padw.append((before, n - m - before))
            pre[2 - ax_np] = before
        vol = np.pad(vol, padw)
        notes.append(f"volume {case.vol.shape[::-1]} zero-padded to a {n}^3 cube")
    return vol, n, pre, notes


def _tfs_view(case: Case, s: float, n: int, pre: np.ndarray):
    """(o, rotation, dr, dc) of the case's view for torch-fourier-slice."""
    # torch-fourier-slice's rotation centre is voxel n//2 (FFT convention); ours
    # is the box centre.  o = world position of its centre.
    o = s * (n // 2 - (case.shape_xyz - 1) / 2.0 - pre)
    # Rotation: columns are the image x axis, the image y axis (rows go down,
    # so -up) and the projection direction, in the volume's xyz frame.
    Rm = np.stack([case.right, -case.up, -case.handedness * case.d], axis=1)
    assert abs(np.linalg.det(Rm) - 1) < 1e-6
    # sub-pixel shift of our pixel grid relative to its image grid
    dr = float(o @ case.up) / s + (case.H // 2 - (case.H - 1) / 2.0)
    dc = float(-(o @ case.right)) / s + (case.W // 2 - (case.W - 1) / 2.0)
    return o, Rm, dr, dc


def _tfs_volume_dft(vt, padn: int):
    """The steps of project_3d_to_2d before the slice: the edge mean taken
    off, padding, the sinc^2 correction, the centred 3D DFT (the per-view
    rows' set-up). Returns (dft, edge)."""
    import torch
    import torch.nn.functional as F
    from torch_fourier_slice.volume_utils import compute_cube_face_averages, separable_sinc2_correction

    edge = compute_cube_face_averages(vt, n=4)
    v = vt - edge
    v = F.pad(v, pad=[padn] * 6, mode="constant", value=0.0)
    v = v / separable_sinc2_correction(tuple(v.shape), device=v.device)
    v = torch.fft.ifftshift(v, dim=(-3, -2, -1))
    dft = torch.fft.rfftn(v, dim=(-3, -2, -1))
    del v
    return torch.fft.fftshift(dft, dim=(-3, -2)), edge


def _tfs_setup(case: Case, tool: str, threads: int):
    """torch-fourier-slice's version, the voxel size and whether the case's
    pixels need the inverse DFT evaluated at their centres; or the row that
    says why the case cannot run."""
    try:
        import torch
        import torch_fourier_slice  # noqa: F401
    except Exception as e:  # noqa: BLE001
        return skipped(tool, f"torch-fourier-slice not importable: {e}")
    torch.set_num_threads(threads)
    version = f"torch-fourier-slice {pkg_version('torch-fourier-slice')} (torch {torch.__version__})"
    s = case.spacing
    if np.ptp(s) > 1e-9 * s.max():
        return skipped(tool, f"needs isotropic voxels; case spacing is {s.tolist()}", version)
    s = float(s[0])
    # Its images have the voxel size as pixel size.  For another pixel size the
    # per-view rows evaluate the band-limited projection (the inverse DFT of the
    # slice) at the case's pixel centres; the full call cannot.
    return version, s, FORCE_TFS_RESAMPLE or abs(case.p - s) > 1e-9 * s


def _tfs_pixel_matrices(case: Case, o: np.ndarray, s: float, M: int) -> tuple[np.ndarray, np.ndarray]:
    """(Ey (H, M), Ex (M//2+1, W)): Ey @ slice @ Ex is the inverse DFT of a
    slice of the M-point padded grid at the case's pixel centres."""
    X = ((np.arange(case.W) - (case.W - 1) / 2.0) * case.p - o @ case.right) / s
    Y = -(((case.H - 1) / 2.0 - np.arange(case.H)) * case.p - o @ case.up) / s
    if max(np.abs(X).max(), np.abs(Y).max()) > M / 2:
        raise ValueError(f"image extends beyond the padded box ({M} voxels)")
    kyi = np.fft.fftfreq(M) * M  # FFT order, integer frequencies
    kxi = np.arange(M // 2 + 1)
    wx = np.full(M // 2 + 1, 2.0)
    wx[0] = 1.0
    if M % 2 == 0:
        wx[-1] = 1.0
    Ey = np.exp(2j * np.pi * np.outer(Y, kyi) / M) / M
    Ex = np.exp(2j * np.pi * np.outer(kxi, X) / M) * wx[:, None] / M
    return Ey, Ex


def peer_torch_fourier_slice(case: Case, threads: int, repeats: int) -> list[Result]:
    tool = "torch-fourier-slice project_3d_to_2d"
    setup = _tfs_setup(case, tool, threads)
    if isinstance(setup, Result):
        return [setup]
    version, s, resample = setup
    import torch
    import torch_fourier_slice as tfs
    from torch_fourier_slice.slice_extraction import extract_central_slices_rfft_3d
    vol, n, pre, notes = _tfs_cube(case)
    o, Rm, dr, dc = _tfs_view(case, s, n, pre)
    R = torch.as_tensor(Rm, dtype=torch.float32)
    vt = torch.from_numpy(np.ascontiguousarray(vol))
    results = []

    # (a) the library's one-call API: pads, corrects, FFTs the volume every call
    try:

        def run_full():
            return tfs.project_3d_to_2d(vt, R)

        times, out = timed(run_full, repeats)
        r = Result(tool=tool + " (full call)", version=version, threads=threads, times_ms=times,
                   time_kind="project_3d_to_2d: 2x padding, sinc^2 correction, 3D FFT, slice, 2D iFFT")  # fmt: skip
        if abs(case.p - s) > 1e-9 * s:
            r.status = "time-only"
            r.notes += notes + [
                f"its {n}x{n} output has the voxel size ({s:g}) as pixel size; the case's pixels are {case.p:.6g}: "
                "no error figure (see the per-view rows, which evaluate the same projection at the case's pixels)"
            ]
        else:
            img = _fourier_shift_crop(out.numpy(), (n // 2 - case.H // 2, n // 2 - case.W // 2), (dr, dc),
                                      case.H, case.W)  # fmt: skip
            r.image = img * s
            r.notes += notes + [
                "trilinear slice of the 2x-padded 3D DFT; output x voxel size; sub-pixel grid offset "
                "(FFT centre n//2 vs box centre) undone by a Fourier shift outside the timing"
            ]
        results.append(r)
    except Exception as e:  # noqa: BLE001
        results.append(Result(tool=tool + " (full call)", version=version, status="failed", notes=[repr(e)]))

    # (b) per-view part only: the volume DFT is computed once (setup), then
    # each projection is the library's slice extraction + 2D inverse FFT.
    # pad_factor 2 is the library default; 3 shows how its error (trilinear
    # interpolation of the DFT) falls with more padding, where memory allows.
    for pad_factor in (2.0, 3.0):
        label = f"{tool} (per view, volume DFT precomputed, pad_factor={pad_factor:g})"
        padn = int((n * (pad_factor - 1.0)) // 2)
        M = n + 2 * padn
        need = 24 * M**3  # bytes, rough peak of the setup
        avail = _mem_available()
        if pad_factor != 2.0 and avail is not None and need > 0.6 * avail:
            results.append(skipped(label, f"setup would need ~{need / 2**30:.1f} GiB of memory, "
                                          f"{avail / 2**30:.1f} GiB available", version))  # fmt: skip
            continue
        dft = None
        try:
            t0 = time.perf_counter()
            dft, edge = _tfs_volume_dft(vt, padn)
            if not resample:
                # phase ramp for our pixel grid (applied to the slice before the iFFT)
                ky = torch.fft.fftshift(torch.fft.fftfreq(M))[:, None]
                kx = torch.fft.rfftfreq(M)[None, :]
                ramp = torch.exp(2j * math.pi * (ky * dr + kx * dc)).to(torch.complex64)
                r0, c0 = M // 2 - case.H // 2, M // 2 - case.W // 2
                if r0 < 0 or c0 < 0:
                    raise ValueError(f"image {case.W}x{case.H} larger than the padded box {M}")
            else:
                # The slice's inverse DFT evaluated at the case's pixel centres.
                Ey, Ex = (torch.as_tensor(a, dtype=torch.complex64) for a in _tfs_pixel_matrices(case, o, s, M))
            setup_ms = (time.perf_counter() - t0) * 1e3

            def run_view():
                sl = extract_central_slices_rfft_3d(volume_rfft=dft, rotation_matrices=R)
                if resample:
                    sl = torch.fft.ifftshift(sl, dim=(-2,))
                    return (Ey @ sl @ Ex).real + edge * n
                sl = sl * ramp
                im = torch.fft.irfftn(torch.fft.ifftshift(sl, dim=(-2,)), dim=(-2, -1), s=(M, M))
                im = torch.fft.fftshift(im, dim=(-2, -1))
                return im[r0 : r0 + case.H, c0 : c0 + case.W] + edge * n

            times, out = timed(run_view, repeats)
            inverse = "inverse DFT evaluated at the case's pixels (two complex matrix products)" if resample else "2D iFFT"
            r = Result(tool=label, version=version, threads=threads, times_ms=times, image=out.numpy() * s,
                       setup_ms=setup_ms,
                       time_kind=f"extract_central_slices_rfft_3d + {inverse}; padding, sinc^2 and 3D FFT as setup")  # fmt: skip
            r.notes += notes + ["same steps as project_3d_to_2d split at the volume DFT"]
            if resample:
                r.notes.append(
                    f"case pixel {case.p:.6g} != voxel {s:g}: the projection, band-limited on the library's "
                    f"{M}x{M} grid, is evaluated at the case's pixel centres instead of the iFFT"
                )
            else:
                r.notes.append("sub-pixel offset (FFT centre n//2 vs box centre) as a phase ramp on the slice")
            results.append(r)
        except Exception as e:  # noqa: BLE001
            results.append(Result(tool=label, version=version, status="failed", notes=[repr(e)]))
        finally:
            dft = None  # free the volume DFT before the next pad factor
    return results


# --------------------------------------------------------------------------
# Batch rows: the case's batch of views in one call per tool
# --------------------------------------------------------------------------


def batch_diffdrr(case: Case, threads: int, repeats: int) -> list[Result]:
    """DiffDRR's batched render: the rays of every view of the batch in one
    DRR.render call."""
    B = len(case.batch_views)
    return _diffdrr_renders(case, threads, repeats, [view_case(case, i) for i in range(B)], f", batch of {B}")


def batch_torch_fourier_slice(case: Case, threads: int, repeats: int) -> list[Result]:
    """torch-fourier-slice's per-view path on the whole batch: the volume
    DFT once (set-up), then one extract_central_slices_rfft_3d call with the
    B rotations and one batched inverse transform."""
    B = len(case.batch_views)
    tool = f"torch-fourier-slice (volume DFT precomputed, pad_factor=2), batch of {B}"
    setup = _tfs_setup(case, tool, threads)
    if isinstance(setup, Result):
        return [setup]
    version, s, resample = setup
    import torch
    from torch_fourier_slice.slice_extraction import extract_central_slices_rfft_3d

    vol, n, pre, notes = _tfs_cube(case)
    padn = n // 2
    M = n + 2 * padn
    try:
        t0 = time.perf_counter()
        vt = torch.from_numpy(np.ascontiguousarray(vol))
        dft, edge = _tfs_volume_dft(vt, padn)
        views = [_tfs_view(view_case(case, i), s, n, pre) for i in range(B)]
        R = torch.as_tensor(np.stack([Rm for _, Rm, _, _ in views]), dtype=torch.float32)  # (B, 3, 3)
        if not resample:
            ky = torch.fft.fftshift(torch.fft.fftfreq(M))[:, None]
            kx = torch.fft.rfftfreq(M)[None, :]
            ramp = torch.stack([torch.exp(2j * math.pi * (ky * dr + kx * dc)) for _, _, dr, dc in views])
            ramp = ramp.to(torch.complex64)
            r0, c0 = M // 2 - case.H // 2, M // 2 - case.W // 2
        else:
            mats = [_tfs_pixel_matrices(view_case(case, i), o, s, M) for i, (o, _, _, _) in enumerate(views)]
            Eys, Exs = zip(*mats)
            Ey = torch.as_tensor(np.stack(Eys), dtype=torch.complex64)  # (B, H, M)
            Ex = torch.as_tensor(np.stack(Exs), dtype=torch.complex64)  # (B, M//2+1, W)
        setup_ms = (time.perf_counter() - t0) * 1e3

        def run_batch():
            sl = extract_central_slices_rfft_3d(volume_rfft=dft, rotation_matrices=R)  # (B, M, M//2+1)
            if resample:
                sl = torch.fft.ifftshift(sl, dim=(-2,))
                return (Ey @ sl @ Ex).real + edge * n
            sl = sl * ramp
            im = torch.fft.irfftn(torch.fft.ifftshift(sl, dim=(-2,)), dim=(-2, -1), s=(M, M))
            im = torch.fft.fftshift(im, dim=(-2, -1))
            return im[:, r0 : r0 + case.H, c0 : c0 + case.W] + edge * n

        times, out = timed(run_batch, repeats)
    except Exception as e:  # noqa: BLE001
        return [Result(tool=tool, version=version, status="failed", notes=[repr(e)])]
    inverse = "inverse DFT at the case's pixels (batched complex matrix products)" if resample else "batched 2D iFFT"
    r = Result(tool=tool, version=version, threads=threads, times_ms=times, image=out.numpy() * s,
               setup_ms=setup_ms, time_kind=f"one extract_central_slices_rfft_3d of {B} rotations + {inverse}")  # fmt: skip
    r.notes += notes
    return [r]


BATCH_PEERS = {"diffdrr": batch_diffdrr, "tfs": batch_torch_fourier_slice}


def fvr_batch_match(case: Case, r: Result) -> tuple[float | None, str | None, str]:
    """(fvr views/s / peer views/s, fvr row name, text) against fvr's fastest
    batch row whose rmse_over_peak is at most the peer's."""
    rows = [f for f in case.fvr_batch if f.get("views_per_s")]
    ok, why = _as_accurate(rows, r)
    if why:
        return None, None, why
    best = max(ok, key=lambda f: f["views_per_s"])
    peer_rate = len(case.batch_views) / (r.median_ms / 1e3)
    ratio = best["views_per_s"] / peer_rate
    return ratio, best.get("name"), f"{ratio:.3g}x by {best.get('name')}"


def print_batch_table(case: Case, results: list[Result], threads: int) -> None:
    B = len(case.batch_views)
    print(f"\n### {case.name}: a batch of {B} views\n")
    print(f"{B} views spread over the sphere, image {case.W}x{case.H} px of {case.p}, {threads} threads; "
          "errors over the whole stack (peak: the stack's)\n")  # fmt: skip
    print("| tool | version | threads | batch time (ms) | views/s | rmse_over_peak | relative_rmse | fvr faster | notes |")
    print("|---|---|---|---|---|---|---|---|---|")
    for f in case.fvr_batch:
        print(
            f"| fvr: {f.get('name', '')} | (from case.json) | {case.threads} | {fmt(f.get('batch_ms'))} | "
            f"{fmt(f.get('views_per_s'))} | {fmt(f.get('rmse_over_peak'))} | {fmt(f.get('relative_rmse'))} | — | "
            "measured by fvr (Prepared::render_many) |"
        )
    for r in results:
        rate = B / (r.median_ms / 1e3) if r.median_ms else None
        print(
            f"| {r.tool} | {r.version} | {fmt(r.threads, 'd') if r.threads else '—'} | {fmt(r.median_ms)} | "
            f"{fmt(rate)} | {fmt(r.rmse_over_peak)} | {fmt(r.relative_rmse)} | {fvr_batch_match(case, r)[2]} | "
            f"{_notes_text(r)} |"
        )


def _mem_available() -> int | None:
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


PEERS = [peer_rtk, peer_plastimatch, peer_astra, peer_diffdrr, peer_torch_fourier_slice]


# --------------------------------------------------------------------------
# Reporting
# --------------------------------------------------------------------------


def fmt(x, spec=".3g"):
    return "—" if x is None else format(x, spec)


def _as_accurate(rows: list, r: Result) -> tuple[list, str | None]:
    """fvr's rows whose rmse_over_peak is at most the peer's, or why there
    are none to compare with."""
    if r.median_ms is None or not rows:
        return [], "—"
    if r.rmse_over_peak is None:
        return [], "— (no error figure to match)"
    ok = [f for f in rows if f.get("rmse_over_peak") is not None and f["rmse_over_peak"] <= r.rmse_over_peak]
    return ok, None if ok else "— (no fvr row this accurate)"


def _notes_text(r: Result) -> str:
    """A peer row's notes column."""
    notes = list(r.notes)
    if r.status in ("skipped", "failed"):
        notes = [f"{r.status.upper()}: " + "; ".join(notes)]
    elif r.time_kind:
        notes.append(f"time = {r.time_kind}")
    if r.setup_ms is not None:
        notes.append(f"setup {r.setup_ms:.0f} ms (not timed)")
    return "; ".join(notes).replace("|", "/")


def fvr_match(case: Case, r: Result) -> tuple[float | None, str | None, str]:
    """(peer time / fvr time, fvr row name, text) against fvr's fastest
    configuration whose rmse_over_peak is at most the peer's."""
    rows = [f for f in case.fvr if f.get("frame_ms") is not None]
    ok, why = _as_accurate(rows, r)
    if why:
        return None, None, why
    best = min(ok, key=lambda f: f["frame_ms"])
    ratio = r.median_ms / best["frame_ms"]
    return ratio, best.get("name"), f"{ratio:.3g}x vs {best.get('name')}"


def ratio_to_fvr(case: Case, r: Result) -> str:
    return fvr_match(case, r)[2]


def print_table(case: Case, results: list[Result], threads: int) -> None:
    nx, ny, nz = case.shape_xyz
    print(f"\n### {case.name}\n")
    print(
        f"volume {nx}x{ny}x{nz}, spacing {case.spacing.tolist()}, image {case.W}x{case.H} px of {case.p}, "
        f"direction {np.round(case.d, 4).tolist()}, {threads} threads\n"
    )
    print("| tool | version | threads | median time (ms) | rmse_over_peak | relative_rmse | time / fvr | notes |")
    print("|---|---|---|---|---|---|---|---|")
    for f in case.fvr:
        print(
            f"| fvr: {f.get('name', '')} | (from case.json) | {case.threads} | {fmt(f.get('frame_ms'))} | "
            f"{fmt(f.get('rmse_over_peak'))} | {fmt(f.get('relative_rmse'))} | 1 (ref) | measured by fvr |"
        )
    for r in results:
        print(
            f"| {r.tool} | {r.version} | {fmt(r.threads, 'd') if r.threads else '—'} | {fmt(r.median_ms)} | "
            f"{fmt(r.rmse_over_peak)} | {fmt(r.relative_rmse)} | {ratio_to_fvr(case, r)} | "
            f"{_notes_text(r)} |"
        )


def machine_info() -> dict:
    cpu = ""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    pkgs = {
        k: pkg_version(k)
        for k in ["numpy", "itk", "itk-rtk", "astra-toolbox", "torch", "diffdrr", "torchio", "torch-fourier-slice"]
    }
    plm = shutil.which("plastimatch")
    if plm:
        try:
            out = subprocess.run([plm, "--version"], capture_output=True, text=True, timeout=60).stdout
            pkgs["plastimatch"] = out.strip().split()[-1] if out.strip() else "?"
        except Exception:  # noqa: BLE001
            pkgs["plastimatch"] = "?"
    try:
        affinity = len(os.sched_getaffinity(0))
    except AttributeError:
        affinity = os.cpu_count()
    return {
        "cpu_model": cpu,
        "logical_cpus": os.cpu_count(),
        "usable_cpus": affinity,
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "packages": {k: v for k, v in pkgs.items() if v},
    }


def result_json(r: Result) -> dict:
    """A peer's row in the --json report (the comparison with fvr added by the caller)."""
    return {
        "tool": r.tool,
        "version": r.version,
        "status": r.status,
        "threads": r.threads,
        "median_ms": r.median_ms,
        "times_ms": r.times_ms,
        "time_covers": r.time_kind if r.times_ms else None,
        "setup_ms": r.setup_ms,
        "rmse_over_peak": r.rmse_over_peak,
        "relative_rmse": r.relative_rmse,
        "notes": r.notes,
    }


def run_peers(peers: list, case: Case, threads: int, repeats: int, ref: np.ndarray | None) -> list[Result]:
    """Every peer's rows on the case, each image (or stack) measured against
    `ref` and flagged when it is too far from it to be the same projection."""
    results = []
    for peer in peers:
        print(f"[{case.name}] running {peer.__name__} ...", file=sys.stderr, flush=True)
        try:
            res = peer(case, threads, repeats)
        except Exception as e:  # noqa: BLE001
            res = [Result(tool=peer.__name__, status="failed", notes=[repr(e)])]
        for r in res:
            if r.image is not None and ref is not None:
                r.rmse_over_peak, r.relative_rmse = errors(r.image, ref)
                if r.image.ndim == 3:
                    r.notes.append(per_view_errors(case, r.image, ref))
                if r.relative_rmse > MISMATCH_RELATIVE_RMSE:
                    what = (
                        "image does not match the reference (set-up or method limit); " + orientation_hint(r.image, ref)
                        if r.image.ndim == 2
                        else "the stack does not match the references"
                    )
                    r.notes.append(f"WARNING: relative_rmse {r.relative_rmse:.2g} > {MISMATCH_RELATIVE_RMSE:g}: {what}")
            results.append(r)
    return results


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("cases", nargs="+", help="case directories (each with a case.json)")
    ap.add_argument("--threads", type=int, default=None, help="threads per tool (default: the case's 'threads')")
    ap.add_argument("--repeats", type=int, default=5, help="timed runs after one warm-up (default 5)")
    ap.add_argument("--json", default=None, help="write all figures to this JSON file")
    ap.add_argument("--only", default=None, help="comma-separated subset: rtk,plastimatch,astra,diffdrr,tfs")
    ap.add_argument("--no-batch", action="store_true", help="skip the batch rows (DiffDRR, torch-fourier-slice)")
    args = ap.parse_args(argv)

    cases = [load_case(p) for p in args.cases]
    # Libraries that read the thread count at import time.
    t_first = args.threads or cases[0].threads
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "ITK_GLOBAL_DEFAULT_NUMBER_OF_THREADS"):
        os.environ[var] = str(t_first)

    peers = PEERS
    batch_peers = list(BATCH_PEERS.values())
    if args.only:
        batch_peers = [BATCH_PEERS[k.strip()] for k in args.only.split(",") if k.strip() in BATCH_PEERS]
    if args.no_batch:
        batch_peers = []
    if args.only:
        keys = {"rtk": peer_rtk, "plastimatch": peer_plastimatch, "astra": peer_astra, "diffdrr": peer_diffdrr,
                "tfs": peer_torch_fourier_slice}  # fmt: skip
        peers = [keys[k.strip()] for k in args.only.split(",")]

    report = {"machine": machine_info(), "repeats": args.repeats, "units": {
        "time": "ms (median over repeats, after one warm-up)",
        "rmse_over_peak": "sqrt(mean((a-ref)^2)) / max|ref|",
        "relative_rmse": "sqrt(mean((a-ref)^2)) / sqrt(mean(ref^2))",
        "setup_ms": "ms, one-time setup not included in the time",
    }, "cases": []}  # fmt: skip

    for case in cases:
        threads = args.threads or case.threads
        results = run_peers(peers, case, threads, args.repeats, case.ref)
        print_table(case, results, threads)
        batch_results: list[Result] = []
        if case.batch_views and batch_peers:
            batch_results = run_peers(batch_peers, case, threads, args.repeats, case.batch_ref)
            print_batch_table(case, batch_results, threads)
        load = os.getloadavg()
        print(f"\n(load average after this case: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on "
              f"{os.cpu_count()} logical CPUs)")  # fmt: skip
        report["cases"].append({
            "load_average_after": list(load),
            "name": case.name,
            "path": os.path.abspath(case.path),
            "volume_shape_xyz": case.shape_xyz.tolist(),
            "spacing": case.spacing.tolist(),
            "image": {"width": case.W, "height": case.H, "pixel_size": case.p},
            "view": {"direction": case.d.tolist(), "right": case.right.tolist(), "up": case.up.tolist()},
            "threads": threads,
            "fvr": case.fvr,
            "peers": [
                {**result_json(r), "time_over_fvr": fvr_match(case, r)[0], "fvr_row_compared": fvr_match(case, r)[1]}
                for r in results
            ],
            "batch": {
                "views": len(case.batch_views),
                "fvr": case.fvr_batch,
                "peers": [
                    {
                        **result_json(r),
                        "views_per_s": len(case.batch_views) / (r.median_ms / 1e3) if r.median_ms else None,
                        "fvr_over_peer_views_per_s": fvr_batch_match(case, r)[0],
                        "fvr_row_compared": fvr_batch_match(case, r)[1],
                    }
                    for r in batch_results
                ],
            },
        })  # fmt: skip
    if args.json:
        os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
        with open(args.json, "w") as f:
            json.dump(report, f, indent=1)
        print(f"\nwrote {args.json}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
