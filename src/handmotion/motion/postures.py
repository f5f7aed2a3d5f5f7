"""Named key postures of a right hand in anatomical joint angles.

Each posture is a ``(15, 3)`` array of (flexion, abduction, twist) radians in MANO joint
order (see ``handmotion.hand.anatomy``), clipped to ``anatomy.ROM_LIMITS``. The procedural
generator (``handmotion.motion.synth``) moves between them.

The postures are written per digit in degrees: a finger by its MCP flexion, PIP flexion,
MCP abduction and (optionally) DIP flexion, which otherwise follows PIP by the DIP/PIP
coupling ratio (facts sheet: DIP ~ 2/3 PIP, [V]); the thumb by CMC flexion, CMC abduction,
CMC twist, MCP flexion and IP flexion. Values are chosen inside the active ROM (Eaton) and,
for everyday grasps, around the functional ranges (Bain et al. 2015: MCP 19-71, PIP 23-87,
DIP 10-64 deg; Hume et al. 1990 mean functional flexion MCP 61, PIP 60, DIP 39, thumb MCP
21, IP 18 deg). Grasp apertures are graded by finger flexion as in the grasp taxonomy of
Feix et al. 2016 (power: large/medium/small diameter; precision: large/medium/small
aperture); the exact numbers are hand-set estimates [assumption]. Thumb CMC abduction and
the relaxed posture were then adjusted toward the real Leap recordings (open hands reach
about the model's rest thumb angle; see docs/synth_vs_real.md, benchmarks/synth_vs_real.py).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import numpy as np

from handmotion.hand.anatomy import DIP_PIP_COUPLING, FINGER_ROWS, ROM_LIMITS

FINGERS = ("index", "middle", "ring", "pinky")


class Finger(NamedTuple):
    """One finger, degrees: MCP flexion, PIP flexion, MCP abduction (+ radial), DIP flexion
    (``None``: DIP/PIP coupling)."""

    mcp: float
    pip: float
    abd: float = 0.0
    dip: float | None = None


class Thumb(NamedTuple):
    """The thumb, degrees: CMC flexion (across the palm), CMC abduction (away from the
    index), CMC twist, MCP flexion, IP flexion."""

    cmc_flex: float
    cmc_abd: float
    cmc_twist: float
    mcp: float
    ip: float


def _fingers(index: Finger, middle: Finger, ring: Finger, pinky: Finger) -> dict[str, Finger]:
    return {"index": index, "middle": middle, "ring": ring, "pinky": pinky}


_FIST_FINGERS = _fingers(Finger(85, 95, -3), Finger(85, 95), Finger(85, 95, 3), Finger(85, 95, 6))
_FOLDED_THUMB = Thumb(40, -5, 0, 40, 30)  # across the folded fingers (counting, pointing)
_POWER_THUMB = {"large": Thumb(30, 20, 0, 10, 10), "medium": Thumb(35, 10, 0, 20, 20), "small": Thumb(40, 0, 0, 30, 35)}


def _counting(n_open: int) -> tuple[dict[str, Finger], Thumb]:
    """American counting: index, +middle, +ring, +pinky, +thumb."""
    order = ("index", "middle", "ring", "pinky")
    spread = {"index": 5, "middle": 0, "ring": -5, "pinky": -10}
    fingers = {
        name: Finger(3, 3, spread[name]) if k < n_open else _FIST_FINGERS[name] for k, name in enumerate(order)
    }
    thumb = Thumb(0, 20, 0, 0, 0) if n_open >= 5 else _FOLDED_THUMB
    return fingers, thumb


_SPECS: dict[str, tuple[dict[str, Finger], Thumb]] = {
    "flat": (_fingers(Finger(0, 0), Finger(0, 0), Finger(0, 0), Finger(0, 0)), Thumb(0, 0, 0, 0, 0)),
    # relaxed hand: flexion cascading from index to little finger [assumption]
    "rest": (_fingers(Finger(25, 20, 3), Finger(30, 25), Finger(35, 30, -4), Finger(40, 30, -10)), Thumb(15, -5, 0, 10, 10)),
    # maximal adjacent-finger spread (facts sheet: 17.2 / 14.3 / 32.1 deg between neighbours)
    "spread": (_fingers(Finger(0, 0, 17), Finger(0, 0, 2), Finger(0, 0, -12), Finger(0, 0, -30)), Thumb(-5, 25, 0, 0, 0)),
    "fist": (_FIST_FINGERS, _FOLDED_THUMB),
    "point": ({**_FIST_FINGERS, "index": Finger(5, 5)}, Thumb(35, -5, 0, 35, 25)),
    "gun": ({**_FIST_FINGERS, "index": Finger(5, 5)}, Thumb(-5, 20, 0, 0, 0)),
    "thumbs_up": (_FIST_FINGERS, Thumb(0, 15, 0, 0, 0)),
    "ok": (_fingers(Finger(40, 60, 0, 40), Finger(15, 15), Finger(15, 15, -5), Finger(15, 15, -12)), Thumb(30, 10, 0, 20, 25)),
    "claw": (_fingers(Finger(0, 75, 5, 60), Finger(0, 75, 0, 60), Finger(0, 75, -5, 60), Finger(0, 75, -10, 60)), Thumb(25, 15, 0, 20, 40)),
    "tip_pinch": (_fingers(Finger(45, 50, 0, 25), Finger(25, 30), Finger(25, 30, -3), Finger(30, 30, -8)), Thumb(30, 10, 0, 15, 20)),
    "lateral_pinch": (_fingers(Finger(55, 75, -3), Finger(65, 85), Finger(70, 85, 3), Finger(70, 85, 6)), Thumb(10, -5, 0, 25, 20)),
    "power_large": (_fingers(*[Finger(35, 40)] * 4), _POWER_THUMB["large"]),
    "power_medium": (_fingers(*[Finger(50, 60)] * 4), _POWER_THUMB["medium"]),
    "power_small": (_fingers(*[Finger(65, 80)] * 4), _POWER_THUMB["small"]),
    "precision_large": (_fingers(Finger(30, 20, 8), Finger(30, 20), Finger(30, 25, -5), Finger(30, 25, -12)), Thumb(30, 25, 0, 5, 5)),
    "precision_medium": (_fingers(Finger(40, 35, 4), Finger(40, 35), Finger(40, 40, -3), Finger(40, 40, -8)), Thumb(35, 15, 0, 10, 15)),
    "precision_small": (_fingers(Finger(50, 50, 0), Finger(50, 50), Finger(50, 55, -2), Finger(50, 55, -5)), Thumb(40, 5, 0, 15, 25)),
    **{f"count_{n}": _counting(n) for n in range(1, 6)},
}

POSTURE_NAMES: tuple[str, ...] = tuple(_SPECS)
# Pinch-like postures: reached faster (facts sheet: pinches take 100-400 ms, [V]).
PINCH_POSTURES: tuple[str, ...] = ("tip_pinch", "lateral_pinch", "ok", "precision_small")


def posture_angles(name: str, dip_pip_ratio: float = DIP_PIP_COUPLING) -> np.ndarray:
    """(15, 3) anatomical angles (radians) of the named posture (see ``POSTURE_NAMES``),
    clipped to ``ROM_LIMITS``; a finger without an explicit DIP flexion gets
    ``dip_pip_ratio`` times its PIP flexion."""
    if name not in _SPECS:
        raise ValueError(f"unknown posture {name!r}; known postures: {', '.join(POSTURE_NAMES)}")
    return _posture_library(float(dip_pip_ratio))[POSTURE_NAMES.index(name)].copy()


def posture_library(dip_pip_ratio: float = DIP_PIP_COUPLING) -> np.ndarray:
    """(P, 15, 3) anatomical angles (radians) of every posture, in ``POSTURE_NAMES`` order."""
    return _posture_library(float(dip_pip_ratio)).copy()


@functools.lru_cache(maxsize=8)
def _posture_library(dip_pip_ratio: float) -> np.ndarray:
    out = np.zeros((len(_SPECS), 15, 3))
    for p, (fingers, thumb) in enumerate(_SPECS.values()):
        for name in FINGERS:
            mcp, pip, dip = FINGER_ROWS[name]
            f = fingers[name]
            out[p, mcp, :2] = np.deg2rad([f.mcp, f.abd])
            out[p, pip, 0] = np.deg2rad(f.pip)
            out[p, dip, 0] = np.deg2rad(f.dip) if f.dip is not None else dip_pip_ratio * np.deg2rad(f.pip)
        cmc, mcp, ip = FINGER_ROWS["thumb"]
        out[p, cmc] = np.deg2rad([thumb.cmc_flex, thumb.cmc_abd, thumb.cmc_twist])
        out[p, mcp, 0] = np.deg2rad(thumb.mcp)
        out[p, ip, 0] = np.deg2rad(thumb.ip)
    out = np.clip(out, ROM_LIMITS[..., 0], ROM_LIMITS[..., 1])
    out.setflags(write=False)
    return out
