"""Stage 2 of path detection: the tape mask's skeleton cut into simple chains.

The mask is thinned (Zhang–Suen) at reduced resolution; junction pixels (crossing number
≥ 3) split the skeleton into branches, and spurs shorter than a few tape widths (the
thinning's whiskers at a corner or a notch) are pruned until none is left. What a junction
means — a crossing passed straight through, a distractor touching the tape, a real branch —
is not decided here: the chains keep a note of which of their ends met a junction, and the
assembly decides by direction and width.

In: the binary mask. Out: :class:`Chains`, in full-resolution pixel coordinates.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from wmrtrack.vision.skeleton import crossing_numbers, order_branches, thin

_SPUR_ROUNDS = 4  # pruning a spur can leave another one behind it; a few rounds suffice


@dataclass(frozen=True)
class Chain:
    """A junction-free run of skeleton pixels (n, 2), full-resolution (x, y), end to end;
    ``at_junction`` whether its (first, last) end met a junction."""

    pixels: np.ndarray
    at_junction: tuple[bool, bool]


@dataclass(frozen=True)
class Chains:
    """The skeleton's open chains, its closed loops, and its junctions (pixels)."""

    open: tuple[Chain, ...]
    loops: tuple[np.ndarray, ...]
    junctions_px: np.ndarray  # (k, 2)


def skeleton_chains(mask: np.ndarray, scale: float, spur_px: float) -> Chains:
    """Chains of the skeleton of ``mask`` (made at ``scale``), in full-scale pixels."""
    if cv2.countNonZero(mask) == 0:
        return Chains((), (), np.empty((0, 2)))
    # the tape covers a small part of the view: all of the topology runs on the mask's
    # bounding box (plus a margin, so the dilations below are not clipped), which thinning
    # cannot leave, and is the same as on the whole image
    x0, y0, bw, bh = cv2.boundingRect(mask)
    margin = 3
    x0, y0 = max(0, x0 - margin), max(0, y0 - margin)
    x1 = min(mask.shape[1], x0 + bw + 2 * margin)
    y1 = min(mask.shape[0], y0 + bh + 2 * margin)
    chains, loops, junctions = _crop_chains(np.ascontiguousarray(mask[y0:y1, x0:x1]), spur_px)

    def full(pix: np.ndarray) -> np.ndarray:
        return (pix + (x0, y0) + 0.5) / scale - 0.5

    return Chains(
        tuple(Chain(full(c.pixels), c.at_junction) for c in chains),
        tuple(full(p) for p in loops),
        full(junctions) if len(junctions) else np.empty((0, 2)),
    )


def _crop_chains(
    mask: np.ndarray, spur_px: float
) -> tuple[list[Chain], list[np.ndarray], np.ndarray]:
    """Chains, loops and junctions of the skeleton of ``mask``, in its own pixels."""
    skel = thin(mask)
    for _ in range(_SPUR_ROUNDS):
        cn = crossing_numbers(skel)
        junction = (cn >= 3).astype(np.uint8)
        junction_zone = cv2.dilate(junction, np.ones((3, 3), np.uint8))
        branches = skel & (1 - junction_zone)
        touching = cv2.dilate(junction_zone, np.ones((3, 3), np.uint8))
        chains: list[Chain] = []
        loops: list[np.ndarray] = []
        spurs = []
        for branch in order_branches(branches):
            if branch.closed:
                loops.append(branch.route_xy.astype(np.float64))
                continue
            pix = branch.route_xy
            ends = (
                bool(touching[int(pix[0, 1]), int(pix[0, 0])]),
                bool(touching[int(pix[-1, 1]), int(pix[-1, 0])]),
            )
            if sum(ends) == 1 and len(branch.pixels_xy) < spur_px:
                spurs.append(branch)
            else:
                chains.append(Chain(pix.astype(np.float64), ends))
        if cv2.countNonZero(junction) == 0 or not spurs:
            break
        for spur in spurs:
            skel[spur.pixels_xy[:, 1], spur.pixels_xy[:, 0]] = 0
        # a junction whose spur is gone is a line again: thin once more and re-split
        skel = thin(skel)
    yx = np.argwhere(junction)
    return chains, loops, yx[:, ::-1].astype(np.float64)
