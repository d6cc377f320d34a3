"""Parts of one window or door joined: frame members, mullions, handles and vision panels that separate masks saw as
pieces of their own (labelled unknown, pipe, valve, vent, window) belong to the window or door whose plane and
outline hold them."""

from __future__ import annotations

import numpy as np

from .lifting import fit_plane
from .plates import plate_axes

PART_LABELS = {"window": ("unknown", "pipe", "valve", "window"),
               "door": ("unknown", "pipe", "valve", "vent", "window", "door")}
"""What each assembly takes in: a door takes its vision panel (labelled window) too."""


def assemble(imap, xyz: np.ndarray, host: str, *, tol_m: float = 0.06, grow_m: float = 0.05, share: float = 0.8,
             min_points: int = 10) -> list[tuple[int, int]]:
    """Join to every `host` instance ("window" or "door", of at least min_points) the instances labelled as its
    PART_LABELS whose points lie, for at least `share` of them, within tol_m of the host's plane and inside its
    outline grown by grow_m. A part with the host's label brings its evidence; a part labelled otherwise brings only
    its points (its label was the piece's, not the assembly's). xyz (N, 3) metres; returns (host id, joined id)
    pairs."""
    joined: list[tuple[int, int]] = []
    hosts = sorted((i for i, inst in imap.instances.items() if inst.label == host), key=lambda i: -len(imap.points_of(i)))
    for h in hosts:
        if h not in imap.instances:
            continue
        own = xyz[imap.points_of(h)]
        if len(own) < min_points:
            continue
        c, n = fit_plane(own)
        rel = own - c
        axes = plate_axes(n, rel - np.outer(rel @ n, n))
        uv = rel @ axes.T
        lo, hi = uv.min(0) - grow_m, uv.max(0) + grow_m
        for o in [i for i, inst in imap.instances.items() if i != h and inst.label in PART_LABELS[host]]:
            idx = imap.points_of(o)
            if not len(idx):
                continue
            rel = xyz[idx] - c
            uv = rel @ axes.T
            inside = (np.abs(rel @ n) <= tol_m) & ((uv >= lo) & (uv <= hi)).all(1)
            if inside.mean() < share:
                continue
            imap.owner[idx] = h
            if imap.instances[o].label == host:
                imap.instances[h].evidence.extend(imap.instances[o].evidence)
            del imap.instances[o]
            joined.append((h, o))
    return joined
