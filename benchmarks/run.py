"""Benchmarks of fitkoch: batch hem generation (jit + vmap over PRNG keys) against a plain
numpy baseline, the 256 x 256 curtain surface, and fitting hems (a fit at a given fold count
against scipy, the fold-count search, the command line on 100 hems).

    python benchmarks/run.py                    # a readable table
    python benchmarks/run.py --json             # one JSON object on stdout, nothing else
    python benchmarks/run.py --only fit,fold    # sections: hems, fit, fold, cli, photo, images, posterior
    python benchmarks/run.py --only cli --cli-hems 10 -v   # fewer hems; progress on stderr
    python benchmarks/run.py --only images [--images-folder ../shared/drape_real]

The float32 figures are measured in this process (x64 off); the float64 ones in a subprocess
with `JAX_ENABLE_X64=1`, since `jax_enable_x64` is process-global (the subprocess starts first
so that its imports overlap this process's, then idles until its turn; nothing is timed while
both run). The numpy baseline
(`benchmarks/baseline.py`, float64) runs in this process. Every timing is wall-clock after
compilation, with `jax.block_until_ready`; hem figures are the best of several repeats, curtain
figures the median. The hem section takes under a minute on a 2-core CPU (~30-40 s); the
fitting sections add their compilations and two command-line runs of 100 hems.

Hem batches are timed two ways: on one XLA device (`jit` + `vmap`), and split over one XLA host
device per core (`XLA_FLAGS=--xla_force_host_platform_device_count=<cores>`, a sharded `jit`).
`hems_per_second` (and `speedup`) is the faster of the two; `hems_per_second_one_device` and
`hems_per_second_sharded` are both in the output. The baseline is one Python process.

Fitting (sections `fit`, `fold`, `cli`; float64, in one subprocess with `JAX_ENABLE_X64=1` and
the caller's own `XLA_FLAGS`, after the hem figures; synchronous CPU dispatch, as the command
line). Top-level keys:

- `fit_seconds`: one fixed-n least-squares problem (arc-length residuals, every latent free,
  capacity n: exactly the baseline's parameters) solved by optimistix Levenberg–Marquardt
  after compilation, each of the `FIT_BATCH` best starts of fitkoch's grid alone, one after
  the other, as scipy solves them: time per start (`fit_seconds_single`: the first start
  alone; `fit_seconds_batched`: all starts in one compiled call, per start, and
  `fit_speedup_batched`), with the library's tolerance (`fitkoch.FitOptions().tol`, as its fits use
  it; scipy keeps its defaults, 1e-8, and both reach the same cost to about 1e-5, the
  difference being fitkoch's leash on the latents' coordinates, which the baseline lacks);
  median over a few low-jitter open targets of `data_synthetic/` (`--fit-targets` takes
  fewer). The two sides are timed in turn, `FIT_ROUNDS` rounds of fitkoch's solves then
  scipy's, medians: a shared machine's speed drifts within minutes, and both should see the
  same. `fit_hem_seconds`: the whole `fit_hem` at that n (staged, nearest-point finish,
  standard errors).
- `fit_compile_seconds` (`fit.compile_seconds`): the first batched call less its median.
- `baseline_fit_seconds`: the same problem in numpy + `scipy.optimize.least_squares` with a
  finite-difference Jacobian (`benchmarks/baseline_fit.py`, method `--baseline-method`, default
  `lm`) from the same starts one after another, per start. `fit_speedup` is the median over
  the targets of baseline / fit. `fit.targets[i]` has both solutions' costs (`fit_cost`,
  `baseline_cost`, per start in `fit_costs`, `baseline_costs`; `cost_rel_diff`, the best fit's
  cost over the best baseline's, less 1) and rms values (`fit_rms`, `baseline_rms`: both from
  the target's own points to the best fit's curve).
- `fold_search_seconds`: `fitkoch._fit.fold_search(prepare_target(points), fabric=fabric,
  n_range=(2, 24))` on `open_n08_low_noise010_even.csv`, the median of the calls after the
  first (which compiles; `fit.fold_search_first_call_seconds`), with the n it chose; and the
  same search as `fit_hem` runs it, stopping once a count is decisive
  (`fit.fold_search_decisive_seconds`, `fit.fold_search_decisive_n`, the counts it fitted
  `fit.fold_search_decisive_counts`).
- `cli_100_hems_seconds`: the wall time of one `fitkoch fit <100 files> --json --fabric 150`
  command (its default `--jobs`: a worker process per CPU; Python start and compilation
  included) with `XDG_CACHE_HOME` pointed at a fresh
  folder: a cold persistent compilation cache; `cli_100_hems_seconds_warm_cache`: the same
  command again with that cache, now filled. The 100 hems are made with fitkoch (n = 4..14 in
  turn, chord 100 cm, fabric 150 cm so that `--fabric` is given, h ~ U(0.4, 0.7), e1 ~
  U(0.1, 0.3), low jitter, 0.05 cm noise, rotated and shifted, fixed seed) as CSV in a temporary
  folder; the fold count is chosen by the command line's search. `--cli-hems N` makes the keys
  `cli_N_hems_seconds[_warm_cache]`; `--cli-fit-fabric` leaves the fabric to be fitted;
  `--cli-extra "--n-min 6 --n-max 9"` passes more options (a quick check, not the figure).
  `fit.cli` has the command, and per run the rows fitted, how many found the true n, the rms.
  The command is `python -m fitkoch` when the package has a `__main__`, else the `fitkoch`
  console script beside this Python (`python -m fitkoch._cli` if there is none).

First photo (section `photo`): `first_photo_seconds` and `first_photo_warm_seconds`, the
whole command `fitkoch fit PHOTO --scale S --json --jobs 1` on one photo (a synthetic render,
or the first JPEG of `--images-folder`) with empty caches (a fresh `XDG_CACHE_HOME`), then
again with them warm, Python's start included: what a new user waits. `fit.photo` has each
run's CPU seconds (user and system, all threads) and the load average at its start: on a
shared machine the CPU seconds show what the command itself cost.

Images (section `images`, float64 too): `outline_ms_per_image` (read, outline, drape metrics),
`fit_ms_per_image` (closed fit with the fold-count search round the outline's node count,
IoU) and `images_per_second`, per image over a second pass of the silhouettes of
`data_synthetic/images` (the first pass compiles: `fit.images_first_pass_seconds`);
`--images-folder ../shared/drape_real --images-every 8` measures real drape tests instead.

Posterior (section `posterior`, float64, pinned to one CPU as the fits): `posterior_seconds`,
`fk.posterior(fit, draws=1000)` (4 chains of 250 draws, 200 warm-up steps each) of the
fold-search hem fitted at its n, after a first call that compiles
(`posterior_first_call_seconds`); `posterior_ess_per_second`, the fewest effective draws
over the reported quantities per second.

The fitting sections' process is pinned to one CPU (the first of the caller's; `--fit-cpus
all` leaves it unpinned), as the command line's workers are: both fitkoch and the scipy
baseline then run on one core, and XLA's intra-op threads, which on a small CPU cost these
small computations more than they gain (an unpinned process took twice the time per solve on
the README's 2-core host), are out of the comparison. The command line it runs gets the
caller's CPUs back. With the default, the fit figures are measured a second time unpinned, in
a process of their own: `fit_speedup_all_cpus`, `fit_seconds_all_cpus`,
`baseline_fit_seconds_all_cpus`, `fit_speedup_batched_all_cpus` (and `fit.all_cpus`);
`fit.cpus` is the CPUs the fits ran on.

Targets checked where measured: `fit_speedup` >= 10, `fold_search_seconds` <= 1 s,
`cli_100_hems_seconds` <= 30 s.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shlex
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

# One XLA host device per core, so that a batch can also be split across the cores (the
# "sharded" figures); the one-device figures use plain jit + vmap on the default device.
# Set before JAX is imported, here and (through the environment) in the worker.
# The fitting figures (and the command line) run in subprocesses with the caller's own
# XLA_FLAGS, as a user would run them.
_CALLER_XLA_FLAGS = os.environ.get("XLA_FLAGS")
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

TARGETS = {  # key: (target, "min" = at least / "max" = at most); checked where measured
    "hems_per_second": (200_000, "min"),
    "speedup": (100, "min"),
    "curtain_surface_ms": (5.0, "max"),
    "fit_speedup": (10, "min"),
    "fold_search_seconds": (1.0, "max"),
    "cli_100_hems_seconds": (30.0, "max"),
    "posterior_seconds": (30.0, "max"),
}

SECTIONS = ("hems", "fit", "fold", "cli", "photo", "images", "posterior")   # --only: some
# Fitting: low-jitter open synthetic targets with 6 <= n <= 12 and noise <= FIT_NOISE cm, the
# least noisy of each n (distinct n, so that each first call compiles): n = 6, 8, 12; the first
# FIT_TARGETS of them by n. (The low-jitter n = 10 target has 0.3 cm noise: there both fits
# run h up to ~1 and stop at different local minima, no measure of speed.)
FIT_TARGETS = 3
FIT_NOISE = 0.1
FIT_SECONDS = 1.0       # timing budget per call after compilation (fold search)
FIT_BATCH = 8           # starts solved together (fitkoch) or one after another (scipy)
FIT_ROUNDS = 5          # timed rounds per target, each: fitkoch's solves, then scipy's
FOLD_TARGET = "open_n08_low_noise010_even.csv"
FOLD_RANGE = (2, 24)
FOLD_REPEATS = (1, 10)  # timed calls after the first (compiling) one; FIT_SECONDS budget
# The command-line run: CLI_HEMS open hems made with fitkoch, n = 4..14 in turn, all with the
# same chord and fabric (so that `--fabric` is given, as in the fit and fold-search figures),
# h and e1 drawn, low jitter, a little noise, rotated and shifted; fixed seed.
CLI_HEMS = 100
CLI_HEM = dict(chord=100.0, fabric=150.0, points=300, noise=0.05, seed=20240601)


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


# --------------------------------------------------------------------------- fitting


def _say(opts, msg):
    if opts.get("verbose"):
        print(f"[bench] {msg}", file=sys.stderr, flush=True)


def _manifest():
    return json.loads((ROOT / "data_synthetic" / "manifest.json").read_text())["files"]


def fit_target_files(count=FIT_TARGETS):
    """The synthetic targets of the fit figures: open, low jitter, 6 <= n <= 12, noise at most
    FIT_NOISE, the least noisy file of each n, the first `count` by n."""
    by_n = {}
    for e in _manifest():
        if (not e["closed"] and e["jitter"] == "low" and 6 <= e["n"] <= 12
                and e["noise"] <= FIT_NOISE):
            if e["n"] not in by_n or e["noise"] < by_n[e["n"]]["noise"]:
                by_n[e["n"]] = e
    return [by_n[n] for n in sorted(by_n)][:count]


def _timed(fn, *args, **kwargs):
    t0 = time.perf_counter()
    out = fn(*args, **kwargs)
    return out, time.perf_counter() - t0


def _repeat(fn, limits, budget=FIT_SECONDS):
    """Call `fn` at least `limits[0]` and at most `limits[1]` times, until `budget` seconds are
    spent; the times of each call."""
    times = []
    while len(times) < limits[0] or (sum(times) < budget and len(times) < limits[1]):
        times.append(_timed(fn)[1])
    return times


def _lm_problems(target, n: int, fabric: float, count: int):
    """The `count` best starts of fitkoch's grid (both fold-1 sides) for the fixed-`n`
    arc-length problem with every latent free, at capacity `n` (exactly the baseline's
    parameters): `(thetas, per, shared, spec, starts)`, `starts` as `(h, e1, sign)`."""
    import math

    from fitkoch._fit.coords import _Spec
    from fitkoch._fit.starts import _best_starts

    spec = _Spec(capacity=n, samples=256, loss="arclength", fabric_free=False, turns=3,
                      polyline=True)
    thetas, per, shared, _ = _best_starts(target, spec, [n], fabric, 0.05, keep=count)
    sig = lambda u: 1 / (1 + math.exp(-float(u)))  # noqa: E731
    starts = [(sig(thetas["h"][i]), sig(thetas["e1"][i]), float(per["sign"][i]))
              for i in range(len(per["sign"]))]
    return thetas, per, shared, spec, starts


def fit_section(opts) -> dict:
    """fit_seconds, compile_seconds and baseline_fit_seconds on a few synthetic targets.

    The compared fit is one least-squares problem solved the same way by both: the fixed-`n`
    arc-length problem (every latent free) from one start, by Levenberg–Marquardt (optimistix
    under jit, scipy's MINPACK with a finite-difference Jacobian). fitkoch solves the
    `FIT_BATCH` best starts of its grid in one compiled call; scipy solves them one after the
    other; both times are per start. The whole `fit_hem` pipeline (staged, with the
    nearest-point finish) is timed too (`fit_hem_seconds`)."""
    import fitkoch as fk
    from fitkoch import _fit
    from fitkoch._fit.batch import _solve
    from fitkoch._fit.problems import _take
    from baseline_fit import FitProblem, baseline_fit, nearest_rms

    rows = []
    for e in fit_target_files(opts.get("fit_targets") or FIT_TARGETS):
        n, fabric = int(e["n"]), float(e["fabric"])
        points = fk.read_curve(ROOT / "data_synthetic" / "hems" / e["file"])
        target = _fit.prepare_target(points)
        thetas, per, shared, spec, starts = _lm_problems(target, n, fabric, FIT_BATCH)
        batch = lambda: _solve(thetas, per, shared, spec, 256,  # noqa: E731
                                    labels=np.arange(len(starts)))
        solved, first = _timed(batch)
        one = _take(thetas, [0]), _take(per, [0])
        single = lambda: _solve(*one, shared, spec, 256)  # noqa: E731
        _timed(single)
        ones = [(_take(thetas, [i]), _take(per, [i])) for i in range(len(starts))]
        in_turn = lambda: [_solve(*o, shared, spec, 256)[0]  # noqa: E731
                           for o in ones]
        _timed(in_turn)
        problems = {s: FitProblem(np.asarray(target.resampled), n, float(target.chord), fabric,
                                  s) for s in (1.0, -1.0)}
        scipy_all = lambda: [  # noqa: E731
            baseline_fit(None, n, float(target.chord), fabric, sg, start=(h, e1),
                         method=opts.get("baseline_method") or "lm", problem=problems[sg])
            for h, e1, sg in starts]
        # Both sides in turn, round after round, so that each sees the machine as the other
        # does (a shared machine's speed drifts by up to 2x within minutes); medians.
        times, single_times, turn_times, base_times = [], [], [], []
        for _ in range(FIT_ROUNDS):
            times.append(_timed(batch)[1])
            single_times.append(_timed(single)[1])
            turn_times.append(_timed(in_turn)[1])
            base = scipy_all()
            base_times.append(sum(b.seconds for b in base))
        costs = [solved[i].cost for i in range(len(starts))]
        pipeline = lambda: fk.fit_hem(points, n=n, fabric=fabric)  # noqa: E731
        r, pipe_first = _timed(pipeline)
        pipe_times = _repeat(pipeline, (2, 5))
        batch_s = statistics.median(times) / len(starts)
        fit_s = statistics.median(turn_times) / len(starts)
        base_s = statistics.median(base_times) / len(starts)
        i_best = int(np.argmin(costs))
        best = base[int(np.argmin([b.cost for b in base]))]
        # Both rms figures on the same points, the target's own (`baseline_fit`'s `rms` is
        # taken on the resampled points its problem was given, a different set).
        base_rms = nearest_rms(np.asarray(target.points), best.problem.curve(best.x))
        row = dict(file=e["file"], n=n, fabric=fabric, noise=e["noise"], points=len(points),
                   starts=len(starts), first_call_seconds=first,
                   compile_seconds=first - statistics.median(times),
                   fit_seconds=fit_s, fit_seconds_batched=batch_s,
                   fit_seconds_single=statistics.median(single_times),
                   baseline_fit_seconds=base_s,
                   baseline_seconds_per_start=[b.seconds for b in base],
                   speedup=base_s / fit_s, speedup_batched=base_s / batch_s,
                   speedup_single=base_s / statistics.median(single_times),
                   fit_cost=costs[i_best], baseline_cost=best.cost,
                   fit_costs=costs, baseline_costs=[b.cost for b in base],
                   fit_rms=nearest_rms(np.asarray(target.points),
                                       _curve(solved[i_best], spec, n)),
                   baseline_rms=base_rms, fit_steps=[solved[i].steps for i in range(len(starts))],
                   baseline_evaluations=[b.calls for b in base],
                   fit_hem_seconds=statistics.median(pipe_times),
                   fit_hem_first_call_seconds=pipe_first, fit_hem_rms=r.rms,
                   fit_hem_h=r.h, fit_hem_e1=r.e1, truth_h=e["h"], truth_e1=e["e1"])
        row["rms_rel_diff"] = abs(row["fit_rms"] - base_rms) / max(base_rms, 1e-12)
        row["cost_rel_diff"] = (costs[i_best] - best.cost) / max(best.cost, 1e-300)
        rows.append(row)
        _say(opts, f"fit {e['file']} (n={n}): per start in turn {fit_s:.3f} s (the first "
                   f"alone {row['fit_seconds_single']:.3f} s, batched "
                   f"{batch_s:.3f} s), baseline {base_s:.3f} s; cost "
                   f"{costs[i_best]:.6g} vs {best.cost:.6g}; fit_hem {row['fit_hem_seconds']:.2f} s")
    med = lambda key: statistics.median(x[key] for x in rows)  # noqa: E731
    return dict(
        fit_seconds=med("fit_seconds"), fit_seconds_single=med("fit_seconds_single"),
        fit_seconds_batched=med("fit_seconds_batched"),
        # The first batched call of this process (the first target) less its median later
        # call: compilation of the fixed-n solve.
        compile_seconds=rows[0]["compile_seconds"],
        compile_seconds_per_target=[x["compile_seconds"] for x in rows],
        baseline_fit_seconds=med("baseline_fit_seconds"),
        speedup=statistics.median(x["speedup"] for x in rows),
        speedup_single=statistics.median(x["speedup_single"] for x in rows),
        speedup_batched=statistics.median(x["speedup_batched"] for x in rows),
        fit_hem_seconds=med("fit_hem_seconds"),
        rms_rel_diff_max=max(x["rms_rel_diff"] for x in rows),
        baseline_method=opts.get("baseline_method") or "lm",
        targets=rows)


def _curve(solved, spec, n):
    """A solve's fitted curve (model frame, flipped by its side), 8·S points."""
    from fitkoch._fit.report import _final_curve
    from fitkoch._fit.sampling import _sampling

    index, weight = _sampling(n, spec._replace(samples=2 * spec.samples), np.float64)
    return np.asarray(_final_curve(solved.theta, solved.args, spec, index, weight)[2])


def fold_section(opts) -> dict:
    """fold_search_seconds: the fold-count search over n = 2..24 of one hem."""
    import fitkoch as fk
    from fitkoch import _fit
    from fitkoch._fit.search import DECISIVE

    e = next(x for x in _manifest() if x["file"] == FOLD_TARGET)
    target = _fit.prepare_target(fk.read_curve(ROOT / "data_synthetic" / "hems" / e["file"]))
    call = lambda: _fit.fold_search(target, fabric=float(e["fabric"]), n_range=FOLD_RANGE)  # noqa: E731
    out, first = _timed(call)
    times = _repeat(call, FOLD_REPEATS)
    _say(opts, f"fold search {e['file']}: first call {first:.2f} s, then {min(times):.3f} s, "
               f"n = {out[0]} (truth {e['n']})")
    # The same search as `fit_hem` runs it, stopping once a count is decisive.
    early = lambda: _fit.fold_search(target, fabric=float(e["fabric"]), n_range=FOLD_RANGE,  # noqa: E731
                                     decisive=DECISIVE)
    out_early, _ = _timed(early)
    times_early = _repeat(early, FOLD_REPEATS)
    return dict(fold_search_seconds=statistics.median(times), fold_search_best=min(times),
                fold_search_first_call_seconds=first, fold_search_repeats=len(times),
                fold_search_n=int(out[0]), fold_search_truth_n=int(e["n"]),
                fold_search_file=e["file"], fold_search_range=list(FOLD_RANGE),
                fold_search_decisive_seconds=statistics.median(times_early),
                fold_search_decisive_n=int(out_early[0]),
                fold_search_decisive_counts=sorted(int(m) for m in out_early[1]))


def make_cli_hems(folder: Path, count: int) -> list:
    """Write `count` synthetic open hems as CSV into `folder` (see CLI_HEM); their truth."""
    import jax
    import fitkoch as fk

    c = CLI_HEM
    rng = np.random.default_rng(c["seed"])
    truth = []
    for i in range(count):
        n = 4 + i % 11
        h, e1 = rng.uniform(0.4, 0.7), rng.uniform(0.1, 0.3)
        p = fk.KochParams(n=n, chord=c["chord"], fabric=c["fabric"], h=h, e1=e1,
                          k=0.1 * c["chord"] / (2 * n), f=0.1)
        pts = np.asarray(fk.buckling_curve(p, key=jax.random.key(c["seed"] + i),
                                           points=c["points"], arclength=True).points)
        a = rng.uniform(-math.pi, math.pi)
        rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
        pts = pts @ rot.T + rng.uniform(-50, 50, 2) + rng.normal(scale=c["noise"], size=pts.shape)
        path = folder / f"hem{i:03d}_n{n:02d}.csv"
        fk.write_curve(path, pts)
        truth.append(dict(file=str(path), n=n, h=h, e1=e1))
    return truth


def cli_command() -> list:
    """How to run fitkoch's command line: `python -m fitkoch` if the package has a
    `__main__`, else the console script beside this Python, else `python -m fitkoch._cli`
    (the module the console script runs)."""
    if (ROOT / "fitkoch" / "__main__.py").is_file():
        return [sys.executable, "-m", "fitkoch"]
    script = Path(sys.executable).parent / "fitkoch"
    if script.is_file() and os.access(script, os.X_OK):
        return [str(script)]
    return [sys.executable, "-m", "fitkoch._cli"]


def _user_env(**extra) -> dict:
    """This process's environment as a user's: the caller's XLA_FLAGS, no x64 switch, no
    compilation cache folder of the caller's, this checkout's fitkoch first on the path."""
    env = dict(os.environ)
    env.pop("JAX_ENABLE_X64", None)
    # The command line's own per-user cache (under XDG_CACHE_HOME) is what is measured, cold
    # then warm: a cache folder of the caller's would make the "cold" run warm.
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    if _CALLER_XLA_FLAGS is None:
        env.pop("XLA_FLAGS", None)
    else:
        env["XLA_FLAGS"] = _CALLER_XLA_FLAGS
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [x for x in [env.get("PYTHONPATH")] if x])
    env.update(extra)
    return env


def _cli_options(opts) -> list:
    """The options of `fitkoch fit` after the files."""
    fabric = [] if opts.get("cli_fit_fabric") else ["--fabric", f"{CLI_HEM['fabric']:g}"]
    return ["--json"] + fabric + shlex.split(opts.get("cli_extra") or "")


def _run_cli(cmd, files, cache: Path, truth: dict, options: list) -> dict:
    argv = cmd + ["fit", *files] + options
    t0 = time.perf_counter()
    proc = subprocess.run(argv, env=_user_env(XDG_CACHE_HOME=str(cache)), capture_output=True,
                          text=True, preexec_fn=_caller_cpus)
    seconds = time.perf_counter() - t0
    rows = []
    for line in proc.stdout.splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            pass
    ok = [r for r in rows if "error" not in r]
    if proc.returncode not in (0, 1) or not rows:
        raise RuntimeError(f"fitkoch fit failed ({proc.returncode}):\n{proc.stderr[-4000:]}")
    return dict(seconds=seconds, returncode=proc.returncode, rows=len(rows), fitted=len(ok),
                errors=[r["error"] for r in rows if "error" in r][:5],
                n_correct=sum(r["n"] == truth[r["file"]]["n"] for r in ok),
                rms_median=statistics.median(r["rms"] for r in ok) if ok else None,
                rms_max=max(r["rms"] for r in ok) if ok else None,
                row_seconds_sum=sum(r["seconds"] for r in ok),
                cache_files=sum(1 for p in cache.rglob("*") if p.is_file()))


def cli_section(opts) -> dict:
    """cli_<N>_hems_seconds: `fitkoch fit` on N hems in one command (default --jobs), compilation included,
    with a fresh (cold) persistent compilation cache, then again with it warm."""
    import tempfile

    count = opts.get("cli_hems") or CLI_HEMS
    cmd = cli_command()
    with tempfile.TemporaryDirectory(prefix="fitkoch-bench-") as tmp:
        folder, cache = Path(tmp) / "hems", Path(tmp) / "cache"
        folder.mkdir()
        cache.mkdir()
        truth = {t["file"]: t for t in make_cli_hems(folder, count)}
        files = list(truth)
        options = _cli_options(opts)
        cold = _run_cli(cmd, files, cache, truth, options)
        _say(opts, f"cli {count} hems, cold cache: {cold['seconds']:.1f} s")
        warm = _run_cli(cmd, files, cache, truth, options)
        _say(opts, f"cli {count} hems, warm cache: {warm['seconds']:.1f} s")
    # A narrowed run (--cli-extra) is no measure of the figure: it gets a key of its own.
    key = f"cli_{count}_hems_{'custom_' if opts.get('cli_extra') else ''}seconds"
    return {key: cold["seconds"], f"{key}_warm_cache": warm["seconds"],
            "cli": dict(hems=count, command=cmd + ["fit", "<files>"] + options,
                        fabric="fitted" if opts.get("cli_fit_fabric") else "given",
                        hem=dict(CLI_HEM, n="4..14 in turn", h="U(0.4, 0.7)",
                                 e1="U(0.1, 0.3)", k="0.1*chord/(2n)", f=0.1),
                        cold_cache=cold, warm_cache=warm)}


FIRST_PHOTO = "silhouette_pyvista_n14_low_noise5_blur10.png"   # of data_synthetic/images


def photo_section(opts) -> dict:
    """`first_photo_seconds`, `first_photo_warm_seconds`: `fitkoch fit PHOTO --scale S --json
    --jobs 1` on one photo (the first JPEG of `--images-folder`, else a synthetic render), as a
    new user runs it: with empty caches (a fresh `XDG_CACHE_HOME`), then again with them
    warm; the whole command, Python's start included."""
    import tempfile

    if opts.get("images_folder"):
        photo, scale = sorted(Path(opts["images_folder"]).glob("*/*.jpg"))[0], 0.137
    else:
        m = json.loads((ROOT / "data_synthetic" / "images" / "manifest.json").read_text())
        e = next(e for e in m["files"] if e["file"] == FIRST_PHOTO)
        photo, scale = ROOT / "data_synthetic" / "images" / FIRST_PHOTO, e["scale_cm_per_px"]
    argv = cli_command() + ["fit", str(photo), "--scale", f"{scale:g}", "--json", "--jobs", "1"]
    times, cpu, load = [], [], []
    with tempfile.TemporaryDirectory(prefix="fitkoch-photo-") as tmp:
        for _ in range(2):
            load.append(os.getloadavg()[0])
            used = _children_cpu()
            t0 = time.perf_counter()
            proc = subprocess.run(argv, env=_user_env(XDG_CACHE_HOME=tmp), capture_output=True,
                                  text=True, preexec_fn=_caller_cpus)
            times.append(time.perf_counter() - t0)
            cpu.append(_children_cpu() - used)
            if proc.returncode != 0:
                raise RuntimeError(f"fitkoch fit failed ({proc.returncode}):\n"
                                   f"{proc.stderr[-4000:]}")
    _say(opts, f"first photo: {times[0]:.1f} s with empty caches, {times[1]:.1f} s warm "
               f"(CPU {cpu[0]:.1f} s, {cpu[1]:.1f} s; load {load[0]:.1f}, {load[1]:.1f})")
    # The CPU seconds (user and system, every thread) tell apart a slower command from a
    # busier machine; the load average is the machine's at each run's start.
    return dict(first_photo_seconds=times[0], first_photo_warm_seconds=times[1],
                first_photo=str(photo.name),
                photo=dict(cpu_seconds=cpu[0], warm_cpu_seconds=cpu[1], load=load[0],
                           warm_load=load[1]))


def _children_cpu() -> float:
    """User and system CPU seconds of this process's waited-for children so far."""
    import resource

    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def images_section(opts) -> dict:
    """Image throughput on the synthetic images of `data_synthetic/images` (or the JPEGs of
    `--images-folder`, e.g. ../shared/drape_real, every `--images-every`-th):
    `outline_ms_per_image` (read, outline, drape metrics), `fit_ms_per_image` (the fit with
    its fold-count search, IoU) and `images_per_second` (both), medians per image over a
    second pass (the first pass compiles; its time is `images_first_pass_seconds`)."""
    import fitkoch as fk
    from fitkoch import _fit
    from fitkoch._fit.image import IMAGE_COUNT, IMAGE_FIT, image_fold_range

    if opts.get("images_folder"):
        files = sorted(Path(opts["images_folder"]).glob("*/*.jpg"))[:: opts.get("images_every", 1)]
        scales = {f: 0.137 for f in files}
    else:
        m = json.loads((ROOT / "data_synthetic" / "images" / "manifest.json").read_text())
        files = [ROOT / "data_synthetic" / "images" / e["file"] for e in m["files"]
                 if e["kind"] == "silhouette"]
        scales = {ROOT / "data_synthetic" / "images" / e["file"]: e["scale_cm_per_px"]
                  for e in m["files"]}
    if not files:
        return {}

    def one(f):
        t0 = time.perf_counter()
        o = fk.image_outline(f)
        metrics = fk.drape_metrics(o.points, scale=scales[f])
        t1 = time.perf_counter()
        r = _fit.fit_closed(o.points * scales[f], ordered=True,
                            n_range=image_fold_range(metrics.nodes), count=IMAGE_COUNT,
                            **IMAGE_FIT)
        iou = fk.outline_iou(np.asarray(r.curve) / scales[f], o.mask)
        return t1 - t0, time.perf_counter() - t1, r.n // 2 == metrics.nodes, iou

    t0 = time.perf_counter()
    for f in files:
        one(f)
    first = time.perf_counter() - t0
    rows = [one(f) for f in files]
    outline = statistics.median(r[0] for r in rows)
    fit = statistics.median(r[1] for r in rows)
    _say(opts, f"images: {len(files)}, outline {1e3 * outline:.1f} ms, fit {1e3 * fit:.0f} ms "
               f"per image (first pass {first:.1f} s)")
    return dict(images_per_second=len(rows) / sum(r[0] + r[1] for r in rows),
                outline_ms_per_image=1e3 * outline, fit_ms_per_image=1e3 * fit,
                images_first_pass_seconds=first, images_count=len(rows),
                images_nodes_right=int(sum(r[2] for r in rows)),
                images_median_iou=statistics.median(r[3] for r in rows),
                images_source=str(opts.get("images_folder") or "data_synthetic/images"))


def posterior_section(opts) -> dict:
    """`posterior_seconds`: 1,000 posterior draws (`fk.posterior`, 4 chains) of one hem's fit
    (the fold-search target at its n, its fabric given), after a first call that compiles;
    `posterior_ess_per_second`: the fewest effective draws over the quantities, per second."""
    import fitkoch as fk

    e = next(x for x in _manifest() if x["file"] == FOLD_TARGET)
    r = fk.fit_hem(fk.read_curve(ROOT / "data_synthetic" / "hems" / e["file"]), n=int(e["n"]),
                   fabric=float(e["fabric"]))
    _, first = _timed(fk.posterior, r, draws=1000)
    post, seconds = _timed(fk.posterior, r, draws=1000)
    ess = min(post.ess.values())
    _say(opts, f"posterior {e['file']}: first call {first:.1f} s, then {seconds:.1f} s, "
               f"{ess:.0f} effective draws at least")
    return dict(posterior_seconds=seconds, posterior_first_call_seconds=first,
                posterior_ess_per_second=ess / seconds, posterior_ess_min=ess,
                posterior_warnings=list(post.warnings), posterior_file=e["file"])


def fit_figures(opts) -> dict:
    """Every fitting figure of `opts["sections"]` (float64; x64 must be on)."""
    import jax

    if jax.numpy.result_type(float) != jax.numpy.float64:
        raise RuntimeError("the fitting figures need JAX_ENABLE_X64=1")
    out, phases = {}, {}
    for name, fn in (("fit", fit_section), ("fold", fold_section), ("cli", cli_section),
                     ("photo", photo_section), ("images", images_section),
                     ("posterior", posterior_section)):
        if name in opts["sections"]:
            t0 = time.perf_counter()
            out.update(fn(opts))
            phases[name] = time.perf_counter() - t0
    out["phase_seconds"] = phases
    return out


# The CPUs the caller gave this process, where the fitting worker pinned itself to one of
# them (`_pin_to_one_cpu`); the command lines it runs get them back.
_CALLER_CPUS = None


def _pin_to_one_cpu():
    """Pin this process to the first of its CPUs, before JAX is imported (XLA sizes its
    thread pool by the CPUs a process may use): as the command line's workers run. On the
    2-core host of the README, one pinned process solved the benchmark's fixed-n problems
    in half the time of an unpinned one (XLA's intra-op threads cost more than they gain on
    these small computations; `--xla_cpu_multi_thread_eigen=false` did not help)."""
    global _CALLER_CPUS
    try:
        cpus = sorted(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpus[0]})
    except (AttributeError, OSError):  # pragma: no cover (not Linux)
        return
    _CALLER_CPUS = cpus


def _caller_cpus():
    """In a child about to run the command line: the caller's CPUs back (see above)."""
    if _CALLER_CPUS is not None:
        os.sched_setaffinity(0, set(_CALLER_CPUS))


def run_fit_worker(opts) -> dict:
    """`fit_figures` in a subprocess with JAX_ENABLE_X64=1 and the caller's XLA_FLAGS (pinned
    to one CPU with `opts["pin"]`)."""
    env = _user_env(JAX_ENABLE_X64="1")
    proc = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--fit-worker",
                           json.dumps(opts)], env=env, stdout=subprocess.PIPE, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"fit worker failed ({proc.returncode}):\n{proc.stdout[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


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


def _hem_results(f32, f64, base) -> dict:
    base_rate = base["baseline_hems_per_second"]
    # The headline is the faster of one device and the batch split over the cores (both jit +
    # vmap of the same generator); both are reported, and the baseline is one Python process.
    head = max(f32["hems_per_second"], f32["hems_per_second_sharded"] or 0)
    head64 = max(f64["hems_per_second"], f64["hems_per_second_sharded"] or 0)
    return dict(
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
    )


def _fit_results(fit: dict) -> dict:
    """The fitting figures: headline keys at the top level (the fit's compile time as
    `fit_compile_seconds`, since `compile_seconds` is the hem batch's), every figure and the
    details under `fit` (there with the issue's names, `compile_seconds` included)."""
    res = {}
    if "fit_seconds" in fit:
        res.update(fit_seconds=fit["fit_seconds"], fit_compile_seconds=fit["compile_seconds"],
                   baseline_fit_seconds=fit["baseline_fit_seconds"],
                   fit_speedup=fit["speedup"], fit_seconds_batched=fit["fit_seconds_batched"],
                   fit_speedup_batched=fit["speedup_batched"],
                   fit_rms_rel_diff_max=fit["rms_rel_diff_max"])
    if "fold_search_seconds" in fit:
        res["fold_search_seconds"] = fit["fold_search_seconds"]
    for key in ("images_per_second", "outline_ms_per_image", "fit_ms_per_image",
                "posterior_seconds", "posterior_ess_per_second"):
        if key in fit:
            res[key] = fit[key]
    for key in fit:
        if key.startswith("cli_") and (key.endswith("_seconds") or key.endswith("_warm_cache")):
            res[key] = fit[key]
        if key.startswith("first_photo_") and key.endswith("_seconds"):
            res[key] = fit[key]
    res["fit"] = fit
    return res


def collect(batch_sizes=None, sections=SECTIONS, fit_opts=None) -> dict:
    t_start = time.perf_counter()
    phases = {}

    def phase(name, fn, *args):
        t0 = time.perf_counter()
        out = fn(*args)
        phases[name] = time.perf_counter() - t0
        return out

    res = {}
    workers = {"float64": _Worker("float64")} if "hems" in sections else {}  # before JAX
    try:
        import jax

        # As the command line and the tests: synchronous CPU dispatch (a fit's many small
        # computations are faster without a dispatch thread).
        jax.config.update("jax_cpu_enable_async_dispatch", False)
        if "hems" in sections and jax.config.jax_enable_x64:  # float32 here unless x64 is on
            workers["float32"] = _Worker("float32")
        info = phase("import_and_machine", machine)
        if "hems" in sections:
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
            res.update(_hem_results(f32, f64, base))
    finally:
        for w in workers.values():
            w.close()
    fit_sections = [x for x in sections if x != "hems"]
    if fit_sections:  # after the hem figures: nothing else runs meanwhile
        fit_opts = dict(fit_opts or {})
        pin = fit_opts.pop("fit_cpus", "one") == "one"
        fit = phase("fitting_subprocess", run_fit_worker,
                    dict(fit_opts, sections=fit_sections, pin=pin))
        res.update(_fit_results(fit))
        if pin and "fit" in fit_sections:
            # The same fit figures unpinned (every CPU of the caller's), for comparison.
            free = phase("fitting_subprocess_all_cpus", run_fit_worker,
                         dict(fit_opts, sections=["fit"], pin=False))
            res.update(fit_speedup_all_cpus=free["speedup"],
                       fit_seconds_all_cpus=free["fit_seconds"],
                       baseline_fit_seconds_all_cpus=free["baseline_fit_seconds"],
                       fit_speedup_batched_all_cpus=free["speedup_batched"])
            res["fit"]["all_cpus"] = free
    res["sections"] = list(sections)
    res["machine"] = info
    res["targets"] = {
        key: dict(target=t, kind=("at least" if kind == "min" else "at most"),
                  value=res[key], met=bool(res[key] >= t if kind == "min" else res[key] <= t))
        for key, (t, kind) in TARGETS.items() if res.get(key) is not None
    }
    res["phase_seconds"] = phases
    res["total_seconds"] = time.perf_counter() - t_start
    return res


def _hem_table(r: dict) -> list:
    lines = [f"hem: n={HEM['n']} chord={HEM['chord']:g} fabric={HEM['fabric']:g} h={HEM['h']:g} "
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
    ]
    return lines


def _fit_table(r: dict) -> list:
    fit, lines = r["fit"], []
    if "fit_seconds" in fit:
        lines += ["the fixed-n arc-length problem (float64), optimistix Levenberg-Marquardt "
                  "under jit against",
                  f"scipy least_squares ({fit['baseline_method']}, 2-point Jacobian), the same "
                  f"{fit['targets'][0]['starts']} starts one after another; seconds per start "
                  "(rms: cm, the target's points to the best fit's curve):",
                  f"{'target':<36} {'n':>3} {'compile s':>10} {'fit s':>8} {'scipy s':>8} "
                  f"{'speedup':>8} {'rms fit':>8} {'rms scipy':>9} {'cost, fit/scipy - 1':>20}"]
        for x in fit["targets"]:
            lines.append(f"{x['file']:<36} {x['n']:>3} {x['compile_seconds']:>10.2f} "
                         f"{x['fit_seconds']:>8.3f} {x['baseline_fit_seconds']:>8.3f} "
                         f"{x['speedup']:>8.3g} {x['fit_rms']:>8.4f} {x['baseline_rms']:>9.4f} "
                         f"{x['cost_rel_diff']:>20.2e}")
        cpus = fit.get("cpus")
        lines += [f"{'median':<36} {'':>3} {'':>10} {fit['fit_seconds']:>8.3f} "
                  f"{fit['baseline_fit_seconds']:>8.3f} {fit['speedup']:>8.3g}",
                  f"(on CPUs {cpus}; all starts in one call: speedup "
                  f"{fit['speedup_batched']:.3g})",
                  f"compile (first call of the process, less a later call's time): "
                  f"{fit['compile_seconds']:.2f} s"]
        if "all_cpus" in fit:
            a = fit["all_cpus"]
            lines.append(f"unpinned (CPUs {a.get('cpus')}): fit {a['fit_seconds']:.3f} s, scipy "
                         f"{a['baseline_fit_seconds']:.3f} s, speedup {a['speedup']:.3g} "
                         f"(one call: {a['speedup_batched']:.3g})")
        lines.append("")
    if "fold_search_seconds" in fit:
        lines += [f"fold search n = {fit['fold_search_range'][0]}..{fit['fold_search_range'][1]}"
                  f" on {fit['fold_search_file']}: {fit['fold_search_seconds']:.3f} s after "
                  f"compilation (first call {fit['fold_search_first_call_seconds']:.2f} s); "
                  f"n = {fit['fold_search_n']} (truth {fit['fold_search_truth_n']})"]
        if "fold_search_decisive_seconds" in fit:
            counts = fit["fold_search_decisive_counts"]
            lines.append(f"  as fit_hem runs it (stopped once decisive, n = {counts[0]}.."
                         f"{counts[-1]} fitted): {fit['fold_search_decisive_seconds']:.3f} s, "
                         f"n = {fit['fold_search_decisive_n']}")
        lines.append("")
    if "images_per_second" in fit:
        lines += [f"images ({fit['images_source']}, {fit['images_count']}): outline "
                  f"{fit['outline_ms_per_image']:.1f} ms, fit {fit['fit_ms_per_image']:.0f} ms "
                  f"per image, {fit['images_per_second']:.2f} images/s after compilation "
                  f"(first pass {fit['images_first_pass_seconds']:.1f} s); nodes right "
                  f"{fit['images_nodes_right']}/{fit['images_count']}, median IoU "
                  f"{fit['images_median_iou']:.4f}", ""]
    if "cli" in fit:
        c = fit["cli"]
        for name, label in (("cold_cache", "cold cache"), ("warm_cache", "warm cache")):
            x = c[name]
            lines.append(f"fitkoch fit, {c['hems']} hems in one command ({label}): "
                         f"{x['seconds']:.1f} s; {x['fitted']} fitted, n right for "
                         f"{x['n_correct']}, median rms {x['rms_median'] or float('nan'):.3f} cm")
        lines.append("")
    return lines


def table(r: dict) -> str:
    lines = [f"fitkoch benchmarks on {r['machine']['cpu']} ({r['machine']['cores']} cores, "
             f"jax {r['machine']['jax']}, {r['machine']['backend']}; "
             f"load {r['machine']['loadavg_1min']:.2f})"]
    if "hems_per_second" in r:
        lines += _hem_table(r) + [""]
    if "fit" in r:
        lines += [""] + _fit_table(r)
    lines += ["targets:"]
    for key, t in r["targets"].items():
        lines.append(f"  {key:<22} {t['value']:>12,.2f}  {t['kind']} {t['target']:<8g} "
                     f"{'MET' if t['met'] else 'NOT MET'}")
    lines.append(f"\n(total {r['total_seconds']:.1f} s)")
    return "\n".join(lines)


def _sections(text):
    got = tuple(x.strip() for x in text.split(",") if x.strip())
    bad = [x for x in got if x not in SECTIONS]
    if bad or not got:
        raise argparse.ArgumentTypeError(f"unknown section(s) {bad}; choose from {SECTIONS}")
    return tuple(x for x in SECTIONS if x in got)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object, nothing else")
    ap.add_argument("--batch-sizes", type=lambda s: tuple(int(b) for b in s.split(",")),
                    help="comma-separated hem batch sizes to try, for both dtypes "
                         f"(default: {BATCH_SIZES}); each costs a compilation")
    ap.add_argument("--only", type=_sections, default=SECTIONS, metavar="SECTIONS",
                    help=f"comma-separated sections to run, of {','.join(SECTIONS)} (default: all)")
    ap.add_argument("--fit-targets", type=int, default=FIT_TARGETS,
                    help=f"synthetic targets of the fit figures (default and most: {FIT_TARGETS})")
    ap.add_argument("--baseline-method", choices=("lm", "trf", "dogbox"), default="lm",
                    help="scipy least_squares method of the fit baseline (default lm)")
    ap.add_argument("--cli-hems", type=int, default=CLI_HEMS,
                    help=f"hems fitted by the command line (default {CLI_HEMS})")
    ap.add_argument("--cli-fit-fabric", action="store_true",
                    help="let the command line fit the fabric length (default: --fabric given)")
    ap.add_argument("--cli-extra", metavar="OPTIONS",
                    help="more options for `fitkoch fit`, e.g. \"--n-min 6 --n-max 9\" for a quick "
                         "check (default: none: the full fold-count search)")
    ap.add_argument("--images-folder", help="images section: a drape_real-like folder "
                    "(fabric_NN/*.jpg, 0.137 cm/px) instead of data_synthetic/images")
    ap.add_argument("--images-every", type=int, default=1,
                    help="images section: every K-th image of --images-folder (default 1)")
    ap.add_argument("--fit-cpus", choices=("one", "all"), default="one",
                    help="CPUs of the fitting sections' process: one (pinned, as the command "
                    "line's workers; default; the fit figures are then measured on all CPUs "
                    "too, as *_all_cpus) or all of the caller's")
    ap.add_argument("-v", "--verbose", action="store_true",
                    help="progress of the fitting sections on stderr")
    ap.add_argument("--worker", choices=["float32", "float64"], help=argparse.SUPPRESS)
    ap.add_argument("--fit-worker", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:  # see _Worker: import, say so, wait for the batch sizes, measure
        import jax  # noqa: F401
        import fitkoch  # noqa: F401

        print("ready", flush=True)
        sizes = json.loads(sys.stdin.readline())
        print(json.dumps(jax_figures(args.worker, sizes or args.batch_sizes)))
        return
    if args.fit_worker:  # see run_fit_worker
        opts = json.loads(args.fit_worker)
        if opts.get("pin"):
            _pin_to_one_cpu()
        import jax

        jax.config.update("jax_cpu_enable_async_dispatch", False)   # as the command line
        out = fit_figures(opts)
        out["cpus"] = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
        print(json.dumps(out))
        return
    if args.cli_hems < 1 or args.fit_targets < 1:
        ap.error("--cli-hems and --fit-targets must be >= 1")
    fit_opts = dict(fit_targets=args.fit_targets, baseline_method=args.baseline_method,
                    cli_hems=args.cli_hems, cli_fit_fabric=args.cli_fit_fabric,
                    cli_extra=args.cli_extra, images_folder=args.images_folder,
                    images_every=max(1, args.images_every), verbose=args.verbose,
                    fit_cpus=args.fit_cpus)
    res = collect(args.batch_sizes, args.only, fit_opts)
    print(json.dumps(res, indent=1) if args.json else table(res))


if __name__ == "__main__":
    main()
