"""Views per second of the Python package: one by one, render_many, and
fvr.dask on a LocalCluster of 1 and 2 worker processes (docs/SCALING.md).

    python python/benches/scaling.py [--size 128] [--image 128] [--views 256] [--kernel es4]

The volume is the blobs phantom of `fvr render --phantom blobs`, built here
in numpy (a few Gaussians); every figure is the median of --repeats runs,
each after one warm-up.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

import numpy as np


def blobs(n: int) -> np.ndarray:
    rng = np.random.default_rng(7)
    z, y, x = np.meshgrid(*(np.arange(n) - (n - 1) / 2,) * 3, indexing="ij")
    out = np.zeros((n, n, n))
    for _ in range(6):
        c = rng.uniform(-n / 6, n / 6, 3)
        s = rng.uniform(n / 14, n / 8)
        out += rng.uniform(0.5, 1.5) * np.exp(-((x - c[0]) ** 2 + (y - c[1]) ** 2 + (z - c[2]) ** 2) / (2 * s * s))
    return out.astype(np.float32)


def median_time(f, repeats: int) -> float:
    f()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        f()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def one_process(args) -> dict:
    """Runs in a child with RAYON_NUM_THREADS set: one by one and render_many."""
    import fvr

    r = fvr.Renderer(fvr.Volume(blobs(args.size)), size=(args.image, args.image), kernel=args.kernel, cache=False)
    views = np.random.default_rng(1).normal(size=(args.views, 3))
    loop = median_time(lambda: [r.render(view=v) for v in views], args.repeats)
    many = median_time(lambda: r.render_many(views), args.repeats)
    return {"one_by_one": args.views / loop, "render_many": args.views / many}


def dask_rates(args) -> dict:
    from dask.distributed import Client, LocalCluster

    import fvr.dask

    vol = blobs(args.size)
    views = np.random.default_rng(1).normal(size=(args.views, 3))
    out = {}
    for workers in (1, 2):
        threads = str(max(1, (os.cpu_count() or 1) // workers))
        with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                          dashboard_address=None, env={"RAYON_NUM_THREADS": threads, "FVR_NO_CACHE": "1"}) as cluster, \
                Client(cluster) as client:
            opts = dict(size=(args.image, args.image), kernel=args.kernel, cache=False)
            run = lambda: fvr.dask.render_views(client, vol, views, block=max(16, args.views // (4 * workers)), **opts).compute()
            t = median_time(run, args.repeats)
            out[f"{workers}_workers"] = args.views / t
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--size", type=int, default=128, help="volume side (voxels)")
    p.add_argument("--image", type=int, default=128, help="image side (pixels)")
    p.add_argument("--views", type=int, default=256)
    p.add_argument("--kernel", default="es4")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.child:
        print(json.dumps(one_process(args)))
        return
    base = [sys.executable, __file__, "--child", "--size", str(args.size), "--image", str(args.image),
            "--views", str(args.views), "--kernel", args.kernel, "--repeats", str(args.repeats)]
    rows = {}
    for threads in ("1", str(os.cpu_count() or 1)):
        env = dict(os.environ, RAYON_NUM_THREADS=threads)
        res = subprocess.run(base, env=env, check=True, capture_output=True, text=True).stdout
        rows[threads] = json.loads(res.strip().splitlines()[-1])
    d = dask_rates(args)
    one = rows["1"]["one_by_one"]
    print(f"{args.size}^3 -> {args.image}^2, {args.kernel}, {args.views} views, views per second (median of {args.repeats}):")
    print("| path | threads | views/s | vs one by one, 1 thread |")
    print("|---|---|---|---|")
    for threads, r in rows.items():
        print(f"| render, one by one | {threads} | {r['one_by_one']:.1f} | {r['one_by_one'] / one:.2f}x |")
        print(f"| render_many | {threads} | {r['render_many']:.1f} | {r['render_many'] / one:.2f}x |")
    for k, v in d.items():
        print(f"| fvr.dask, {k.replace('_', ' ')} | {(os.cpu_count() or 1)} in all | {v:.1f} | {v / one:.2f}x |")


if __name__ == "__main__":
    main()
