"""The files a collection's result is saved as (known before any work, so that they can be checked)."""

from __future__ import annotations

import os

__all__ = ["pair_file_names", "SUMMARY_FILES"]

SUMMARY_FILES = ("summary.json", "summary.csv")


def pair_file_names(names) -> dict:
    """{(i, j): 'stem_i__to__stem_j.npz'} for every ordered pair of shapes (stems numbered if not unique)."""
    stems = [os.path.splitext(os.path.basename(x))[0] for x in names]
    if len(set(stems)) < len(stems):
        stems = [f"{s}_{i}" for i, s in enumerate(stems)]
    n = len(stems)
    return {(i, j): f"{stems[i]}__to__{stems[j]}.npz" for i in range(n) for j in range(n) if i != j}
