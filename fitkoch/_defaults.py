"""The default cloth of `CurtainParams` and `SkirtParams`, the dress form's measures
(`FORM`, the paper's Fig. 7) and the posterior's draws (`POSTERIOR`), in one place that
imports nothing: the parameter classes, `dress_form` and `posterior` take them from here, and
so does the command line (whose `--help` and checks must answer without importing JAX)."""

CURTAIN = dict(n=10, width=200.0, drop=200.0, fabric=400.0, h=0.5, e1=0.2, k=8.0, f=0.6,
               uneven=0.7, curves=9, rows=256, cols=256)
SKIRT = dict(n=12, length=60.0, hem_fabric=200.0, h=0.5, e1=0.1, k=0.0, f=0.0, curves=9,
             rows=128, cols=256)
FORM = dict(waist_girth=60.0, hip_girth=85.0, waist_to_hip=15.0, below_hip=11.0)
# `posterior`'s chains, and its draws: at least `min_chain_draws` a chain (split R-hat halves
# each chain; two or three draws a chain had given an R-hat of NaN, which no warning caught,
# or an internal error at one), at most `max_draws` in all (10**12 had aborted the process
# when its arrays were allocated).
POSTERIOR = dict(chains=4, min_chain_draws=10, max_draws=1_000_000)
