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
from collections.abc import Iterator
from dataclasses import dataclass, replace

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
        ``"auto"`` (measured from the image, see :func:`appearance_candidates`), ``"dark"``
        (tape darker than the floor) or ``"light"``.
    color_bgr
        If given, segment by closeness to this colour instead of by brightness (for a
        coloured tape on a floor of similar brightness); ``polarity`` is then ignored.
    contrast
        Minimum relative darkness (or lightness, or colour closeness) of a tape pixel, as a
        fraction of the floor's brightness; with ``"auto"``, the most it may be (it is set
        to half the tape's measured contrast when that is lower).
    """

    width_m: float = 0.019
    polarity: str = "auto"
    color_bgr: tuple[int, int, int] | None = None
    contrast: float = 0.35

    def __post_init__(self) -> None:
        if not (math.isfinite(self.width_m) and self.width_m > 0.0):
            raise ValueError(f"tape width must be > 0 m, got {self.width_m!r}")
        if self.polarity not in ("auto", "dark", "light"):
            raise ValueError(
                f"tape polarity must be 'auto', 'dark' or 'light', got {self.polarity!r}"
            )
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
        dark = tape.polarity != "light"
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


def usable_mask(shape: tuple[int, int], exclude_px: list[np.ndarray] | None) -> np.ndarray:
    """A 0/1 uint8 image of ``shape`` (h, w): 0 inside the excluded polygons (the robot)."""
    usable = np.ones(shape, dtype=np.uint8)
    for poly in exclude_px or []:
        cv2.fillPoly(usable, [np.round(poly).astype(np.int32).reshape(-1, 1, 2)], 0)
    return usable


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


# ------------------------------------------------------------------ appearance ("auto")
_TAPE_SHARE = 0.003  # the tape's strongest pixels: ~1 % of a view is tape, take its core
_MIN_CONTRAST = 0.06  # below this even a clean tape cannot be told from floor texture
_MIN_CHROMA = 12.0  # [Lab units] a colour difference a tape shows and a floor's grain does not


def describe(tape: TapeSpec) -> str:
    """'dark', 'light' or 'colour (B, G, R)', with the contrast used."""
    kind = tape.polarity if tape.color_bgr is None else f"colour {tuple(tape.color_bgr)} (BGR)"
    return f"{kind}, contrast {tape.contrast:.2f}"


def appearance_candidates(
    image: np.ndarray, tape: TapeSpec, tape_px: float, usable: np.ndarray | None = None
) -> Iterator[TapeSpec]:
    """What the tape may look like, when ``tape.polarity == "auto"``, most likely first.

    First the brightness step: the structures of the tape's width that differ most from
    the floor around them (against a median of the floor, which a thin tape cannot bias,
    and away from the excluded region — the robot, its white marker), and whether they are
    darker or lighter; the contrast threshold is half that step (never above
    ``tape.contrast``). Then, only if the caller asks for more (no path came of it) and
    something differs from the floor in hue, that colour: for a tape with no brightness
    step (blue on grey of its brightness). An explicit polarity or colour is the only one.
    """
    if tape.polarity != "auto" or tape.color_bgr is not None:
        yield tape if tape.polarity != "auto" else replace(tape, polarity="dark")
        return
    polarity, level = _brightness_step(image, tape_px, usable)
    contrast = min(tape.contrast, 0.5 * level)
    if contrast < _MIN_CONTRAST:
        # nothing tape-like over the view (a few short strips, no tape at all), so the
        # polarity measured means nothing either: the usual dark tape at the configured
        # contrast, so that what little stands out is found and reported
        polarity, contrast = "dark", tape.contrast
    yield replace(tape, polarity=polarity, contrast=float(contrast))
    colour = _colour_guess(image, tape_px, usable)
    if colour is not None:
        yield replace(tape, polarity="dark", color_bgr=colour)


def _half(image: np.ndarray, usable: np.ndarray | None):
    h, w = image.shape[:2]
    small = cv2.resize(image, (w // 2, h // 2), interpolation=cv2.INTER_AREA)
    use = (
        np.ones(small.shape[:2], bool)
        if usable is None
        else usable[::2, ::2][: h // 2, : w // 2] > 0
    )
    return small, use


def _strongest(values: np.ndarray, use: np.ndarray) -> np.ndarray:
    """The pixels among ``use`` where ``values`` is in its top ``_TAPE_SHARE``."""
    v = values[use]
    if v.size < 100:
        return np.zeros_like(use)
    return use & (values >= np.quantile(v, 1.0 - _TAPE_SHARE))


def _brightness_step(
    image: np.ndarray, tape_px: float, usable: np.ndarray | None
) -> tuple[str, float]:
    """("dark" | "light", relative step) of the most tape-like structures (at half size)."""
    small, use = _half(image, usable)
    gray = small if small.ndim == 2 else cv2.cvtColor(small, cv2.COLOR_BGR2GRAY)
    k = min(255, 2 * math.ceil(1.5 * tape_px / 2) + 1)  # half size: 3 tape widths across
    floor = cv2.medianBlur(gray, k).astype(np.float32)
    diff = gray.astype(np.float32) - floor
    rel = np.abs(diff) / np.maximum(floor, 1.0)
    rel[np.abs(diff) < MIN_TAPE_STEP_GREY] = 0.0
    # structures at least 3 px wide at half size: seams, grain and noise go, the tape stays
    wide = cv2.morphologyEx(rel, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    sel = _strongest(wide, use)
    if not sel.any():
        return "dark", 0.0
    polarity = "dark" if float(np.median(diff[sel])) < 0.0 else "light"
    # the upper quartile: the blurred edges of a thin tape are among the selected pixels
    return polarity, float(np.quantile(rel[sel], 0.75))


def _colour_guess(
    image: np.ndarray, tape_px: float, usable: np.ndarray | None
) -> tuple[int, int, int] | None:
    """The colour of the structure that differs most from the floor around it in hue
    (a blue tape on a grey floor of its brightness), or None if nothing does."""
    if image.ndim != 3:
        return None
    small, use = _half(image, usable)
    lab = cv2.cvtColor(small, cv2.COLOR_BGR2LAB).astype(np.float32)
    k = 2 * math.ceil(1.5 * tape_px / 2) + 1  # wider than the tape: the floor around it
    bg = cv2.medianBlur(cv2.cvtColor(small, cv2.COLOR_BGR2LAB), min(k, 255) | 1)
    bg = bg.astype(np.float32)
    chroma = np.hypot(lab[..., 1] - bg[..., 1], lab[..., 2] - bg[..., 2])
    chroma = cv2.morphologyEx(chroma, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    sel = _strongest(chroma, use)
    if not sel.any() or float(np.median(chroma[sel])) < _MIN_CHROMA:
        return None
    b, g, r = (round(float(np.median(small[..., c][sel]))) for c in range(3))
    return (b, g, r)
