"""Benchmarks of fitkoch: batch hem generation (jit + vmap over PRNG keys) against a plain
numpy baseline, and the 256 x 256 curtain surface.

    python benchmarks/run.py           # a readable table
    python benchmarks/run.py --json    # one JSON object on stdout, nothing else

The float32 figures are measured in this process (x64 off); the float64 ones in a subprocess
with `JAX_ENABLE_X64=1`, since `jax_enable_x64` is process-global (the subprocess starts first
so that its imports overlap this process's, then idles until its turn; nothing is timed while
both run). The numpy baseline
(`benchmarks/baseline.py`, float64) runs in this process. Every timing is wall-clock after
compilation, with `jax.block_until_ready`; hem figures are the best of several repeats, curtain
figures the median. The whole run takes under a minute on a 2-core CPU (~30-40 s).

Hem batches are timed two ways: on one XLA device (`jit` + `vmap`), and split over one XLA host
device per core (`XLA_FLAGS=--xla_force_host_platform_device_count=<cores>`, a sharded `jit`).
`hems_per_second` (and `speedup`) is the faster of the two; `hems_per_second_one_device` and
`hems_per_second_sharded` are both in the output. The baseline is one Python process.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

# One XLA host device per core, so that a batch can also be split across the cores (the
# "sharded" figures); the one-device figures use plain jit + vmap on the default device.
# Set before JAX is imported, here and (through the environment) in the worker.
os.environ.setdefault("XLA_FLAGS", f"--xla_force_host_platform_device_count={os.cpu_count() or 1}")

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(ROOT))

# The hem of the headline: n = 8 folds, 1000 points each.
HEM = dict(n=8, chord=100.0, fabric=150.0, h=0.5, e1=0.2, k=2.0, f=0.3)
POINTS = 1000
# Batch sizes tried. On a small CPU, batches of ~500-2000 hems beat huge ones: a batch's
# output (8 or 16 KB a hem) then stays in cache instead of page-faulting in fresh memory.
# Each size costs a compilation of 2-7 s, and the whole run must stay under a minute: float64
# is measured at the batch size float32 chose; `--batch-sizes` tries others, for both.
BATCH_SIZES = {"float32": (500, 1000, 4000), "float64": (1000,)}
HEM_SECONDS = 0.25      # timing budget per batch size (after compilation)
MIN_REPEATS = 5
CURTAIN = dict(rows=256, cols=256, curves=9)
CURTAIN_REPEATS = 60
BASELINE_HEMS = 200
BASELINE_REPEATS = 3

TARGETS = {  # key: (target, "min" = at least / "max" = at most)
    "hems_per_second": (200_000, "min"),
    "speedup": (100, "min"),
    "curtain_surface_ms": (5.0, "max"),
}


# --------------------------------------------------------------------------- JAX figures


def _time_batches(jax, compiled, b, place):
    times, seed, spent = [], 1, 0.0
    while len(times) < MIN_REPEATS or spent < HEM_SECONDS:
        keys = jax.block_until_ready(place(jax.random.split(jax.random.key(seed), b)))
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(keys))
        dt = time.perf_counter() - t0
        times.append(dt)
        spent += dt
        seed += 1
    return times


def _hem_batch(jax, fitkoch, dtype, batch_sizes):
    """Hems per second for each batch size (best of repeats), and the compile time of each:
    on one device (`jit` + `vmap`), and sharded over one host device per core."""
    import numpy as np
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    jnp = jax.numpy
    p = fitkoch.KochParams(**{k: (v if k == "n" else jnp.asarray(v, dtype)) for k, v in HEM.items()})
    batch = jax.vmap(lambda key: fitkoch.generate_curve(p, key=key, points=POINTS).points)
    devices = jax.devices()
    shard = NamedSharding(Mesh(np.array(devices), ("cores",)), PartitionSpec("cores"))
    variants = {"one_device": (jax.jit(batch), lambda x: x),
                "sharded": (jax.jit(batch, in_shardings=shard, out_shardings=shard),
                            lambda x: jax.device_put(x, shard))}
    sizes = {}
    for b in batch_sizes:
        entry = {}
        for name, (gen, place) in variants.items():
            if name == "sharded" and (len(devices) < 2 or b % len(devices)):
                continue
            keys = place(jax.random.split(jax.random.key(0), b))
            t0 = time.perf_counter()
            compiled = gen.lower(keys).compile()
            compile_s = time.perf_counter() - t0
            out = jax.block_until_ready(compiled(keys))
            if out.dtype != dtype or out.shape != (b, POINTS, 2):
                raise RuntimeError(f"hem batch is {out.dtype} {out.shape}, expected {dtype} "
                                   f"{(b, POINTS, 2)}")
            if not bool(jnp.all(jnp.isfinite(out))):
                raise RuntimeError("hem batch holds non-finite points")
            del out
            times = _time_batches(jax, compiled, b, place)
            entry[name] = dict(hems_per_second=b / min(times),
                               median_hems_per_second=b / statistics.median(times),
                               repeats=len(times), compile_seconds=compile_s)
        sizes[str(b)] = entry
    return sizes


def _curtain(jax, fitkoch, dtype):
    """Median ms of `curtain_surface` (256 x 256 from 9 curves) after compilation."""
    cp = fitkoch.CurtainParams(**CURTAIN)
    draws = fitkoch.draw_standard(key=jax.random.key(0), n=cp.n, dtype=dtype)
    t0 = time.perf_counter()
    grid, stack = jax.block_until_ready(fitkoch.curtain_surface(cp, draws))
    first = time.perf_counter() - t0
    if grid.dtype != dtype or grid.shape != (CURTAIN["rows"], CURTAIN["cols"], 3):
        raise RuntimeError(f"curtain grid is {grid.dtype} {grid.shape}")
    times = []
    for _ in range(CURTAIN_REPEATS):
        t0 = time.perf_counter()
        jax.block_until_ready(fitkoch.curtain_surface(cp, draws))
        times.append(time.perf_counter() - t0)
    return dict(median_ms=1e3 * statistics.median(times), best_ms=1e3 * min(times),
                first_call_seconds=first)


def jax_figures(dtype_name: str, batch_sizes=None) -> dict:
    """Every JAX figure for one float dtype; x64 must already match `dtype_name`."""
    import jax
    import fitkoch

    dtype = jax.numpy.dtype(dtype_name)
    if jax.numpy.result_type(float) != dtype:
        raise RuntimeError(f"default float is {jax.numpy.result_type(float)}, wanted {dtype} "
                           "(set JAX_ENABLE_X64 accordingly)")
    batch_sizes = BATCH_SIZES[dtype_name] if batch_sizes is None else batch_sizes
    t0 = time.perf_counter()
    sizes = _hem_batch(jax, fitkoch, dtype, batch_sizes)
    t1 = time.perf_counter()
    curtain = _curtain(jax, fitkoch, dtype)
    curtain["phase_seconds"] = time.perf_counter() - t1
    sizes_s = t1 - t0
    def best(variant):
        have = [b for b in sizes if variant in sizes[b]]
        if not have:
            return None, None
        b = max(have, key=lambda b: sizes[b][variant]["hems_per_second"])
        return int(b), sizes[b][variant]

    b1, one = best("one_device")
    bs, sharded = best("sharded")
    return dict(dtype=dtype_name, batch_size=b1, hems_per_second=one["hems_per_second"],
                compile_seconds=one["compile_seconds"],
                batch_size_sharded=bs,
                hems_per_second_sharded=sharded["hems_per_second"] if sharded else None,
                devices=len(jax.devices()), batch_sizes=sizes,
                hem_phase_seconds=sizes_s,
                curtain_surface_ms=curtain["median_ms"], curtain=curtain)


class _Worker:
    """`jax_figures` in a subprocess with x64 set for its dtype. It starts at once, so that its
    imports overlap the parent's, and waits (idle) for `run` before it measures anything."""

    def __init__(self, dtype_name: str):
        self.dtype_name = dtype_name
        env = dict(os.environ, JAX_ENABLE_X64="1" if dtype_name == "float64" else "0")
        self.proc = subprocess.Popen(
            [sys.executable, str(Path(__file__).resolve()), "--worker", dtype_name], env=env,
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.ready = False

    def wait_ready(self):
        if not self.ready:
            line = self.proc.stdout.readline()
            if line.strip() != "ready":
                self._fail(line)
            self.ready = True

    def run(self, batch_sizes=None) -> dict:
        self.wait_ready()
        out, err = self.proc.communicate(json.dumps(list(batch_sizes) if batch_sizes else None)
                                         + "\n")
        if self.proc.returncode != 0:
            self._fail(out, err)
        return json.loads(out)

    def close(self):
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()

    def _fail(self, out="", err=None):
        if err is None:
            self.close()
            err = self.proc.stderr.read()
        raise RuntimeError(f"{self.dtype_name} worker failed ({self.proc.returncode}):\n"
                           f"{out[-2000:]}\n{err[-4000:]}")


# --------------------------------------------------------------------------- baseline


def baseline_figures() -> dict:
    import numpy as np
    from baseline import baseline_hems

    best = float("inf")
    for r in range(BASELINE_REPEATS):
        rng = np.random.default_rng(r)
        t0 = time.perf_counter()
        for hem in baseline_hems(BASELINE_HEMS, rng, points=POINTS, **HEM):
            pass
        best = min(best, time.perf_counter() - t0)
    assert hem.shape == (POINTS, 2)
    return dict(baseline_hems_per_second=BASELINE_HEMS / best, baseline_hems=BASELINE_HEMS,
                baseline_repeats=BASELINE_REPEATS)


# --------------------------------------------------------------------------- machine


def machine() -> dict:
    import jax
    import jaxlib
    import numpy as np

    model, flags = "", ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name") and not model:
                model = line.split(":", 1)[1].strip()
            if line.startswith("flags") and not flags:
                flags = line + " "
    except OSError:
        pass
    model = model or platform.processor() or platform.machine()
    return dict(cpu=model, processor=platform.processor(), cores=os.cpu_count(),
                avx512=" avx512f " in flags, platform=platform.platform(),
                python=platform.python_version(), jax=jax.__version__,
                jaxlib=jaxlib.__version__, numpy=np.__version__,
                backend=jax.default_backend(), devices=[str(d) for d in jax.devices()],
                loadavg_1min=os.getloadavg()[0])


# --------------------------------------------------------------------------- main


def collect(batch_sizes=None) -> dict:
    t_start = time.perf_counter()
    phases = {}

    def phase(name, fn, *args):
        t0 = time.perf_counter()
        out = fn(*args)
        phases[name] = time.perf_counter() - t0
        return out

    workers = {"float64": _Worker("float64")}   # before this process imports JAX
    try:
        import jax

        if jax.config.jax_enable_x64:  # float32 in this process unless x64 is on here
            workers["float32"] = _Worker("float32")
        info = phase("import_and_machine", machine)
        for w in workers.values():
            w.wait_ready()
        phases["workers_ready"] = time.perf_counter() - t_start
        base = phase("baseline", baseline_figures)
        if "float32" in workers:
            f32 = phase("float32", workers["float32"].run, batch_sizes)
        else:
            f32 = phase("float32", jax_figures, "float32", batch_sizes)
        # float64 at the float32 batch size unless told otherwise (each size is a compile).
        f64 = phase("float64_subprocess", workers["float64"].run,
                    batch_sizes or (f32["batch_size"],))
    finally:
        for w in workers.values():
            w.close()
    base_rate = base["baseline_hems_per_second"]
    # The headline is the faster of one device and the batch split over the cores (both jit +
    # vmap of the same generator); both are reported, and the baseline is one Python process.
    head = max(f32["hems_per_second"], f32["hems_per_second_sharded"] or 0)
    head64 = max(f64["hems_per_second"], f64["hems_per_second_sharded"] or 0)
    res = dict(
        hems_per_second=head,
        hems_per_second_float64=head64,
        baseline_hems_per_second=base_rate,
        speedup=head / base_rate,
        speedup_float64=head64 / base_rate,
        hems_per_second_one_device=f32["hems_per_second"],
        hems_per_second_one_device_float64=f64["hems_per_second"],
        speedup_one_device=f32["hems_per_second"] / base_rate,
        hems_per_second_sharded=f32["hems_per_second_sharded"],
        hems_per_second_sharded_float64=f64["hems_per_second_sharded"],
        devices=f32["devices"],
        batch_size=f32["batch_size"],
        batch_size_float64=f64["batch_size"],
        curtain_surface_ms=f32["curtain_surface_ms"],
        curtain_surface_ms_float64=f64["curtain_surface_ms"],
        compile_seconds=f32["compile_seconds"],
        compile_seconds_float64=f64["compile_seconds"],
        hem=dict(HEM, points=POINTS),
        batch_sizes=dict(float32=f32["batch_sizes"], float64=f64["batch_sizes"]),
        curtain=dict(CURTAIN, float32=f32["curtain"], float64=f64["curtain"]),
        dtype=dict(
            hems_per_second="float32 (x64 off, in process)",
            hems_per_second_float64="float64 (JAX_ENABLE_X64=1, subprocess)",
            baseline="float64 numpy + scipy.interpolate.BSpline, one hem at a time",
            curtain_surface_ms="float32; curtain_surface_ms_float64: float64 subprocess",
        ),
        baseline=base,
        machine=info,
    )
    res["targets"] = {
        key: dict(target=t, kind=("at least" if kind == "min" else "at most"),
                  value=res[key], met=bool(res[key] >= t if kind == "min" else res[key] <= t))
        for key, (t, kind) in TARGETS.items()
    }
    res["phase_seconds"] = phases
    res["total_seconds"] = time.perf_counter() - t_start
    return res


def table(r: dict) -> str:
    lines = [f"fitkoch benchmarks on {r['machine']['cpu']} ({r['machine']['cores']} cores, "
             f"jax {r['machine']['jax']}, {r['machine']['backend']}; "
             f"load {r['machine']['loadavg_1min']:.2f})",
             f"hem: n={HEM['n']} chord={HEM['chord']:g} fabric={HEM['fabric']:g} h={HEM['h']:g} "
             f"e1={HEM['e1']:g} k={HEM['k']:g} f={HEM['f']:g}, {POINTS} points",
             "",
             f"{'batch size':>12} {'variant':>11} {'float32 hems/s':>16} {'float64 hems/s':>16}"]
    for b in sorted(set(r["batch_sizes"]["float32"]) | set(r["batch_sizes"]["float64"]), key=int):
        for v in ("one_device", "sharded"):
            cells = [f"{r['batch_sizes'][d][b][v]['hems_per_second']:16,.0f}"
                     if v in r["batch_sizes"][d].get(b, {}) else f"{'-':>16}"
                     for d in ("float32", "float64")]
            lines.append(f"{b:>12} {v:>11} {cells[0]} {cells[1]}")
    lines += [
        "",
        f"{'figure':<28} {'float32':>14} {'float64':>14}",
        f"{'hems/s one device':<28} {r['hems_per_second_one_device']:14,.0f} "
        f"{r['hems_per_second_one_device_float64']:14,.0f}",
        f"{'  batch size':<28} {r['batch_size']:14d} {r['batch_size_float64']:14d}",
        f"{'  compile (s)':<28} {r['compile_seconds']:14.2f} {r['compile_seconds_float64']:14.2f}",
        f"{'numpy baseline hems/s':<28} {r['baseline_hems_per_second']:14,.0f} {'(float64)':>14}",
        f"{'hems/s sharded (' + str(r['devices']) + ' devices)':<28} "
        f"{r['hems_per_second_sharded'] or 0:14,.0f} {r['hems_per_second_sharded_float64'] or 0:14,.0f}",
        f"{'hems/s (headline: faster)':<28} {r['hems_per_second']:14,.0f} {r['hems_per_second_float64']:14,.0f}",
        f"{'speedup vs baseline':<28} {r['speedup']:14.0f} {r['speedup_float64']:14.0f}",
        f"{'curtain 256x256 (ms, med)':<28} {r['curtain_surface_ms']:14.3f} "
        f"{r['curtain_surface_ms_float64']:14.3f}",
        "",
        "targets:",
    ]
    for key, t in r["targets"].items():
        lines.append(f"  {key:<22} {t['value']:>12,.2f}  {t['kind']} {t['target']:<8g} "
                     f"{'MET' if t['met'] else 'NOT MET'}")
    lines.append(f"\n(total {r['total_seconds']:.1f} s)")
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object, nothing else")
    ap.add_argument("--batch-sizes", type=lambda s: tuple(int(b) for b in s.split(",")),
                    help="comma-separated hem batch sizes to try, for both dtypes "
                         f"(default: {BATCH_SIZES}); each costs a compilation")
    ap.add_argument("--worker", choices=["float32", "float64"], help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:  # see _Worker: import, say so, wait for the batch sizes, measure
        import jax  # noqa: F401
        import fitkoch  # noqa: F401

        print("ready", flush=True)
        sizes = json.loads(sys.stdin.readline())
        print(json.dumps(jax_figures(args.worker, sizes or args.batch_sizes)))
        return
    res = collect(args.batch_sizes)
    print(json.dumps(res, indent=1) if args.json else table(res))


if __name__ == "__main__":
    main()
