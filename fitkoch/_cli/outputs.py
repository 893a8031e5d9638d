"""The outputs of `fitkoch fit` beside the rows: the progress line and the `--summary` CSV,
written as the rows come."""

from __future__ import annotations

import os
import sys
from pathlib import Path

from .common import _strict


class _Progress:
    """A one-line progress bar on stderr (`\r`-updated), shown on a terminal or when asked."""

    def __init__(self, total: int, on: bool):
        self.total, self.on, self.done = total, on, 0

    def step(self, name: str):
        self.done += 1
        if self.on:
            filled = round(30 * self.done / self.total)
            print(f"\r[{'#' * filled}{'.' * (30 - filled)}] {self.done}/{self.total} "
                  f"{name[-40:]:40s}", end="" if self.done < self.total else "\n",
                  file=sys.stderr, flush=True)


SUMMARY_COLUMNS = ("file", "folder", "row", "kind", "units", "n", "nodes", "outline_nodes",
                   "h", "e1", "k", "f", "f_upper", "excess_cv", "fabric", "radius", "chord",
                   "fold_height", "second_level", "rms", "iou",
                   "drape_coefficient", "node_spacing_cv", "converged", "outliers", "seconds",
                   "warnings", "error")
# With `--posterior`: each quantity's 90 % interval (`h_lo`, `h_hi`, ...; `0` and the upper
# limit for an amplitude the data bound; empty where the row names it unidentified) and the
# fitted count's probability, before `converged`.
POSTERIOR_QUANTITIES = ("h", "e1", "k", "f", "fabric", "radius", "fold_height", "second_level",
                        "excess_cv")
POSTERIOR_COLUMNS = tuple(f"{q}_{end}" for q in POSTERIOR_QUANTITIES
                          for end in ("lo", "hi")) + ("p_n",)


def summary_columns(posterior: bool = False) -> tuple:
    """The `--summary` table's columns, with the posterior's where it is sampled."""
    if not posterior:
        return SUMMARY_COLUMNS
    at = SUMMARY_COLUMNS.index("converged")
    return SUMMARY_COLUMNS[:at] + POSTERIOR_COLUMNS + SUMMARY_COLUMNS[at:]


class _Summary:
    """The `--summary` table, written as the rows come: made (empty of rows) before the
    first fit, so that an output that cannot be written fails at once; the old table, of an
    earlier run, removed then, so that it is never taken for this run's. The rows go to
    `<summary>.part` (flushed one by one); `finish` adds the folders' means and renames it
    to the summary, so that a table under the summary's name is always a whole run's. An
    interrupted run leaves its rows so far in the `.part` file."""

    def __init__(self, path: Path, posterior: bool = False):
        import csv

        self.path, self.part = Path(path), Path(path).with_name(Path(path).name + ".part")
        if self.path.is_dir():
            raise IsADirectoryError(f"{self.path}: is a folder; give a file name for the "
                                    "summary")
        try:
            self.fh = open(self.part, "w", newline="")
        except OSError as err:
            raise PermissionError(f"{self.part}: cannot write the summary "
                                  f"({err.strerror or type(err).__name__})") from None
        self.path.unlink(missing_ok=True)
        self.columns = summary_columns(posterior)
        self.writer = csv.DictWriter(self.fh, fieldnames=self.columns, extrasaction="ignore")
        self.writer.writeheader()
        self.fh.flush()
        self.rows = []

    def add(self, row: dict) -> None:
        r = _summary_row(row)
        self.rows.append(r)
        self.writer.writerow(r)
        self.fh.flush()

    def close(self) -> None:
        """Stop (an interrupted run): the rows so far stay in the `.part` file."""
        self.fh.close()

    def finish(self) -> None:
        from collections import defaultdict

        import numpy as np

        by_folder = defaultdict(list)
        for r in self.rows:
            by_folder[r["folder"]].append(r)
        for folder, group in by_folder.items():
            mean = {"file": folder, "folder": folder, "row": "folder mean",
                    "warnings": f"{sum(bool(r.get('warnings')) for r in group)} of "
                                f"{len(group)} warned",
                    "error": f"{sum('error' in r for r in group)} of {len(group)} failed"}
            for col in self.columns[5:-1]:
                if col == "f_upper" or col in POSTERIOR_COLUMNS:   # bounds, no means
                    continue
                # not of a row that names it unidentified (the fabric free: a point of a
                # ridge of equal fits, whose mean over a folder measures nothing)
                vals = [r[col] for r in group if isinstance(r.get(col), (int, float))
                        and col not in (r.get("unidentified") or ())]
                if vals:
                    mean[col] = round(float(np.mean(vals)), 6)
            self.writer.writerow(mean)
        self.fh.close()
        os.replace(self.part, self.path)


def _summary_row(row: dict) -> dict:
    """A JSON row as the summary writes it: its warnings' codes joined by `;`, its outliers'
    count."""
    out = {**_strict(row), "folder": str(Path(row["file"]).parent), "row": "target"}
    if "warnings" in row:
        out["warnings"] = ";".join(w.split(":", 1)[0] for w in row["warnings"])
    if "outliers" in row:
        out["outliers"] = row["outliers"]["count"]
    if "posterior" in row:
        post = row["posterior"]
        for name, s in post["summary"].items():
            if s is not None and name in POSTERIOR_QUANTITIES:
                out[f"{name}_lo"], out[f"{name}_hi"] = s["lo"], s["hi"]
        out["p_n"] = post["n_probabilities"].get(str(row["n"]))
    return out
