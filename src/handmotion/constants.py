"""Constants that several layers act on, each named once and imported everywhere else
(DESIGN.md: one fact, one home). Joint counts live with the joint names
(hand/joints.py); loss weights live in the fit configs (fit/config.py).
"""

from __future__ import annotations

#: The motion prior's frame rate (frames per second) and clip length (frames): HMP's
#: 128-frame clips at 30 fps. Inputs at other rates are resampled at the boundary;
#: outputs are written at the input's own rate.
PRIOR_FPS = 30.0
CLIP_LENGTH = 128
#: Prior training clips are cut from recorded joint trajectories every this many frames
#: (overlapping: the recordings are short; motion/prepare.py).
TRAJECTORY_CLIP_STRIDE = 32
#: Playback speeds the trajectories are cut at by default (1 = as recorded; motion/prepare.py).
TRAJECTORY_SPEEDS: tuple[float, ...] = (1.0,)

#: Hand sides, as every container and model names them.
SIDES: tuple[str, ...] = ("right", "left")
#: Shape coefficients per hand (MANO's and openhand's betas).
NUM_BETAS = 10

#: A hand track survives detection gaps up to this long (seconds), in ``handmotion
#: detect`` and ``handmotion fit`` alike; the motion prior fills the frames in between.
MAX_GAP_S = 2.0

#: Test-time-augmentation views per frame (crops of the hand through the landmark
#: network) in ``handmotion detect`` and ``handmotion fit``; docs/speed.md measures what
#: each number buys against the paper's 11 whole-frame views (``observe.tta.PAPER_VIEWS``).
TTA_VIEWS = 3

#: Seeds of held-out generated motions start here: training clips use seeds below it,
#: the benchmark, the demo and the evaluations at or above it.
EVAL_SEED_BASE = 10**9
#: The demo's held-out generated motion.
DEMO_SEED = EVAL_SEED_BASE + 7

#: One colour per track (RGB, 0-255), cycled by track id, shared by every drawing of a
#: track (keypoints.mp4, overlay.mp4). Okabe-Ito colours: orange, sky blue, bluish
#: green, reddish purple, vermillion, blue, yellow; distinct under the common
#: colour-vision deficiencies and readable over skin and backgrounds.
TRACK_PALETTE_RGB: tuple[tuple[int, int, int], ...] = (
    (230, 159, 0), (86, 180, 233), (0, 158, 115), (204, 121, 167), (213, 94, 0), (0, 114, 178), (240, 228, 66),
)


def track_color(track_id: int) -> tuple[int, int, int]:
    """The RGB colour of track ``track_id`` (cycled through ``TRACK_PALETTE_RGB``)."""
    return TRACK_PALETTE_RGB[track_id % len(TRACK_PALETTE_RGB)]
