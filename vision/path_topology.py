"""Stage 2 of path detection: the tape mask's skeleton cut into simple chains.

The mask is thinned (Zhang–Suen) at reduced resolution; junction pixels (crossing number
≥ 3) split the skeleton into branches and spurs shorter than a few tape widths are pruned.

In: the binary mask. Out: simple chains of pixels (full-resolution coordinates).
"""

from __future__ import annotations

import cv2
import numpy as np

from wmrtrack.vision.path_types import PathDetectionError
from wmrtrack.vision.skeleton import crossing_numbers, order_branches, thin


def skeleton_chains(mask: np.ndarray, scale: float, spur_px: float) -> list[np.ndarray]:
    """Simple chains of the skeleton of ``mask`` (made at ``scale``), in full-scale pixels."""
    # the tape covers a small part of the view: all of the topology runs on the mask's
    # bounding box (plus a margin, so the dilations below are not clipped), which thinning
    # cannot leave, and is the same as on the whole image
    x0, y0, bw, bh = cv2.boundingRect(mask)
    margin = 3
    x0, y0 = max(0, x0 - margin), max(0, y0 - margin)
    x1 = min(mask.shape[1], x0 + bw + 2 * margin)
    y1 = min(mask.shape[0], y0 + bh + 2 * margin)
    chains = _crop_chains(np.ascontiguousarray(mask[y0:y1, x0:x1]), scale, spur_px, (x0, y0))
    return [(pix + (x0, y0) + 0.5) / scale - 0.5 for pix in chains]


def _crop_chains(
    mask: np.ndarray, scale: float, spur_px: float, origin: tuple[int, int]
) -> list[np.ndarray]:
    """Simple chains of the skeleton of ``mask`` (cut out at ``origin``), in its own pixels."""
    skel = thin(mask)
    for _ in range(4):
        cn = crossing_numbers(skel)
        junction = (cn >= 3).astype(np.uint8)
        junction_zone = cv2.dilate(junction, np.ones((3, 3), np.uint8))
        branches = skel & (1 - junction_zone)
        touching = cv2.dilate(junction_zone, np.ones((3, 3), np.uint8))
        chains = []
        spurs = []
        for branch in order_branches(branches):
            if branch.closed:
                raise PathDetectionError("the tape forms a closed loop; the path must be open")
            pix = branch.route_xy
            ends_at_junction = [bool(touching[int(pix[k, 1]), int(pix[k, 0])]) for k in (0, -1)]
            if sum(ends_at_junction) == 1 and len(branch.pixels_xy) < spur_px:
                spurs.append(branch)
            else:
                chains.append((pix, ends_at_junction))
        if cv2.countNonZero(junction) == 0:
            break
        if not spurs:
            y, x = np.argwhere(junction)[0]
            raise PathDetectionError(
                "the tape branches or crosses itself near pixel "
                f"({(x + origin[0]) / scale:.0f}, {(y + origin[1]) / scale:.0f}); "
                "an open path without crossings is needed"
            )
        for spur in spurs:
            skel[spur.pixels_xy[:, 1], spur.pixels_xy[:, 0]] = 0
        # a junction whose spur is gone is a line again: thin once more and re-split
        skel = thin(skel)
    else:
        raise PathDetectionError("the tape's skeleton does not simplify to a path")
    return [pix for pix, _ in chains]
