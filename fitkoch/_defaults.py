"""The default cloth of `CurtainParams` and `SkirtParams`, in one place that imports nothing:
the parameter classes take their defaults from here, and so does the command line's
`generate curtain` / `generate skirt` (whose `--help` must answer without importing JAX)."""

CURTAIN = dict(n=10, width=200.0, drop=200.0, fabric=400.0, h=0.5, e1=0.2, k=8.0, f=0.6,
               uneven=0.7, curves=9, rows=256, cols=256)
SKIRT = dict(n=12, length=60.0, hem_fabric=200.0, h=0.5, e1=0.1, k=0.0, f=0.0, curves=9,
             rows=128, cols=256)
