"""Stage 1 of path detection: how much each pixel looks like tape.

The floor brightness is estimated by a grey-level closing (dark tape) or opening (light
tape) wider than the tape, and the image is divided by it: a lighting gradient or a vignette
cancels, and a fixed ratio threshold separates tape from floor.

In: the image and what the tape looks like (:class:`TapeSpec`). Out: :class:`Planes` (the
tape-ness signal and its background, which the measurement samples) and the binary mask the
topology stage thins.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

# [grey levels] least step between floor and tape that counts as tape: several times the
# sensor noise of a webcam (2–3 grey levels), so a black or nearly black image has no tape
MIN_TAPE_STEP_GREY = 12.0


@dataclass(frozen=True)
class TapeSpec:
    """What the tape looks like.

    Parameters
    ----------
    width_m
        Tape width [m].
    polarity
        ``"dark"`` (tape darker than the floor) or ``"light"``.
    color_bgr
        If given, segment by closeness to this colour instead of by brightness (for a
        coloured tape on a floor of similar brightness); ``polarity`` is then ignored.
    contrast
        Minimum relative darkness (or lightness, or colour closeness) of a tape pixel, as a
        fraction of the floor's brightness.
    """

    width_m: float = 0.019
    polarity: str = "dark"
    color_bgr: tuple[int, int, int] | None = None
    contrast: float = 0.35

    def __post_init__(self) -> None:
        if not (math.isfinite(self.width_m) and self.width_m > 0.0):
            raise ValueError(f"tape width must be > 0 m, got {self.width_m!r}")
        if self.polarity not in ("dark", "light"):
            raise ValueError(f"tape polarity must be 'dark' or 'light', got {self.polarity!r}")
        if not 0.0 < self.contrast < 1.0:
            raise ValueError(f"tape contrast must be in (0, 1), got {self.contrast!r}")


BG_SCALE = 4  # the floor-brightness estimate is computed at 1/4 resolution


@dataclass(frozen=True)
class Planes:
    """Tape-ness as signal / background, kept apart so it is only divided where sampled.

    ``signal`` full-resolution float32 (grey level, or distance to the tape colour);
    ``background`` the same with the tape erased, at 1/BG_SCALE; ``dark`` whether the
    tape makes the signal smaller than the background.
    """

    signal: np.ndarray
    background: np.ndarray
    dark: bool
    half: np.ndarray | None = None  # signal at exactly half size (INTER_AREA), if made


def step_grey(signal: np.ndarray, background: np.ndarray, dark: bool) -> np.ndarray:
    """How much darker (lighter) than the floor each pixel is, in grey levels."""
    return background - signal if dark else signal - background


def strength(signal: np.ndarray, background: np.ndarray, dark: bool) -> np.ndarray:
    # the step, not 1 − signal/background: on a floor too dark to measure (a black image)
    # the ratio is 0/0, which the old form made full-strength tape everywhere
    return np.clip(step_grey(signal, background, dark) / np.maximum(background, 1.0), 0.0, 1.0)


def make_planes(image: np.ndarray, tape: TapeSpec, tape_px: float) -> Planes:
    if tape.color_bgr is not None:
        img = image if image.ndim == 3 else cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
        diff = img.astype(np.float32) - np.asarray(tape.color_bgr, np.float32)
        # tape pixels are *close* to the tape colour: small signal, like a dark tape
        signal = np.sqrt(np.sum(diff * diff, axis=2))
        dark = True
    else:
        gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        signal = gray.astype(np.float32)
        dark = tape.polarity == "dark"
    h, w = signal.shape
    if h % BG_SCALE or w % BG_SCALE:
        return Planes(signal, _background(signal, tape_px, erase_dark=dark), dark)
    # area averaging by 2 twice is averaging by 4 (to float rounding), and the half-size
    # image is the one the topology works on: one full-size pass instead of two
    half = cv2.resize(signal, (w // 2, h // 2), interpolation=cv2.INTER_AREA)
    return Planes(signal, _background(half, tape_px / 2, erase_dark=dark, scale=2), dark, half)


def tape_strength(image: np.ndarray, tape: TapeSpec, tape_px: float) -> np.ndarray:
    """Per-pixel tape-ness in [0, 1] (0 floor, ~1 full tape contrast), float32.

    The background is the floor brightness with the tape erased by a grey closing (or
    opening) wider than the tape; dividing by it cancels lighting gradients.
    """
    planes = make_planes(image, tape, tape_px)
    h, w = planes.signal.shape
    bg = cv2.resize(planes.background, (w, h), interpolation=cv2.INTER_LINEAR)
    return strength(planes.signal, bg, planes.dark).astype(np.float32)


def _background(g: np.ndarray, tape_px: float, erase_dark: bool, scale: int = 1) -> np.ndarray:
    """Floor level with tape-sized features removed, at 1/BG_SCALE of full resolution.

    ``g`` is the signal at 1/``scale`` of full resolution, ``tape_px`` in its pixels.
    """
    h, w = g.shape[:2]
    f = BG_SCALE // scale
    small = cv2.resize(g, (max(1, w // f), max(1, h // f)), interpolation=cv2.INTER_AREA)
    k = 2 * math.ceil(0.75 * tape_px * scale / BG_SCALE) + 3
    kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (k, k))
    op = cv2.MORPH_CLOSE if erase_dark else cv2.MORPH_OPEN
    small = cv2.morphologyEx(small, op, kernel)
    return cv2.blur(small, (k, k))


# holes in the mask up to this many tape widths long (at one width wide) are worn tape, not
# floor between two tapes: a worn patch or a glare streak inside the tape
_HOLE_WIDTHS = 4.0


def tape_mask(
    planes: Planes,
    usable: np.ndarray,
    tape: TapeSpec,
    scale: float,
    tape_px: float,
) -> np.ndarray:
    """The 0/1 mask of tape pixels at ``scale`` of full resolution (the topology's).

    Worn tape leaves lighter patches inside the tape and ragged edges; a hole in the mask
    becomes a loop of the skeleton, a loop two junctions. Holes smaller than a few tape
    widths (by area) are filled, and cracks narrower than half a tape width are closed,
    both before thinning; neither can join two tapes lying apart.
    """
    h, w = planes.signal.shape
    size_small = (max(1, round(w * scale)), max(1, round(h * scale)))
    halved = planes.half is not None and size_small == planes.half.shape[::-1]
    if halved:
        sig_small = planes.half
        use_small = usable[::2, ::2]  # what INTER_NEAREST picks at exactly half size
    else:
        sig_small = cv2.resize(planes.signal, size_small, interpolation=cv2.INTER_AREA)
        use_small = cv2.resize(usable, size_small, interpolation=cv2.INTER_NEAREST)
    bg_small = cv2.resize(planes.background, size_small, interpolation=cv2.INTER_LINEAR)
    strength_small = strength(sig_small, bg_small, planes.dark)
    # relative contrast alone sees tape in sensor noise on a very dark floor: a tape pixel
    # must also stand out by a few noise levels in absolute terms
    visible = step_grey(sig_small, bg_small, planes.dark) >= MIN_TAPE_STEP_GREY
    mask = ((strength_small >= tape.contrast) & visible).astype(np.uint8)
    if cv2.countNonZero(mask) == 0:
        return mask
    width_small = tape_px * scale
    k = int(max(1, round(0.5 * width_small)))
    if k >= 2:
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
        mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, kernel)
    mask = _fill_small_holes(mask, _HOLE_WIDTHS * width_small * width_small)
    # the excluded region goes last: a hole the robot's mask cuts is not a hole in the tape
    return mask & (use_small > 0).astype(np.uint8)


def _fill_small_holes(mask: np.ndarray, max_area_px: float) -> np.ndarray:
    contours, hierarchy = cv2.findContours(mask, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
    if hierarchy is None:
        return mask
    holes = [
        c
        for c, (_, _, _, parent) in zip(contours, hierarchy[0], strict=True)
        if parent >= 0 and cv2.contourArea(c) <= max_area_px
    ]
    if holes:
        mask = mask.copy()
        cv2.drawContours(mask, holes, -1, 1, thickness=cv2.FILLED)
    return mask
