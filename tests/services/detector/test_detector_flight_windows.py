"""Windows of flights that went wrong, replayed through the current floor path (tests/data/detector_flights/):
at a T under a braking vehicle and over a sharp hairpin's vertex the path goes on (never ``end``: the route's end is
metres away), and a curve leaving the view by its side border is no fold (no path doubles back on itself)."""

from __future__ import annotations

import signal
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[3]
FLIGHTS = REPO / "tests" / "data" / "detector_flights"
sys.path.insert(0, str(REPO / "tools"))

import detector_corpus  # noqa: E402

MAX_PATH_M = 2.5  # the view reaches 2 m ahead: a longer path runs over itself
MIN_STEP_COS = 0.0  # an S-bend's path turns by far less than 90 degrees from one 5 cm step to the next


def replay(name: str) -> list[tuple[np.ndarray, str | None, str | None]]:
    """(path, end, branch choice) per frame of the window ``name``."""
    with np.load(FLIGHTS / name) as data:
        corpus = dict(data)
    answers = detector_corpus.replay(corpus)
    offsets = answers["path_offsets"]
    result = []
    for i, end in enumerate(answers["ends"]):
        decision = answers["decisions"][i]
        choice = None if np.isnan(decision[0]) else detector_corpus.CHOICES[int(decision[0])]
        result.append((answers["paths"][offsets[i]:offsets[i + 1]], detector_corpus.ENDS[int(end)], choice))
    return result


@pytest.mark.parametrize("name", [
    "t-junction-3-v1-f90.npz", "hairpin-203-v1-f95.npz", "hairpin-203-v0.5-f120.npz", "hairpin-5-v0.5-f850.npz",
    "hairpin-201-v0.5-f700.npz",
])
def test_the_path_goes_on_where_the_flight_took_it_for_an_end(name: str) -> None:
    frames = replay(name)
    ends = [end for _, end, _ in frames]
    assert "end" not in ends, f"frames {[i for i, end in enumerate(ends) if end == 'end']} of {len(ends)}: end"
    assert all(len(path) >= 2 for path, _, _ in frames), "a frame without a path"
    if name.startswith("t-junction"):
        assert [choice for _, _, choice in frames if choice] == ["left"], "the T is decided once, left (its plan)"


def step_turns(path: np.ndarray) -> tuple[np.ndarray, float]:
    """The cosines of the turns from one step of ``path`` to the next (steps of no length left out), and its length."""
    steps = np.diff(path, axis=0)
    lengths = np.linalg.norm(steps, axis=1)
    steps, lengths = steps[lengths > 1e-6], lengths[lengths > 1e-6]
    return np.einsum("ij,ij->i", steps[:-1], steps[1:]) / (lengths[:-1] * lengths[1:]), float(lengths.sum())


def test_a_curve_leaving_by_the_side_border_does_not_double_back() -> None:
    for i, (path, end, _) in enumerate(replay("sbend-4-v0.5-f470.npz")):
        cos, length = step_turns(path)
        assert length <= MAX_PATH_M, f"frame {i}: a path of {length:.2f} m"
        assert len(cos) == 0 or cos.min() >= MIN_STEP_COS, f"frame {i}: the path turns back ({cos.min():.2f})"
        assert end != "end", f"frame {i}: end"


def test_taking_off_over_a_dash_the_path_runs_on_along_the_dashes() -> None:
    """Taking off over the start of a dash, the camera sees that dash and the next: the path runs on along them.
    It doubled back at the first dash's end, whose width was measured short (the end passed for a hairpin's fold),
    and the memory kept that way: the vehicle turned round and flew the dashed loop backwards."""
    frames = replay("dashed-loop-s17-v0.5-f30.npz")
    for i, (path, _, _) in enumerate(frames):
        if len(path) < 2:
            continue  # below the floor path's height: no path
        away = np.linalg.norm(path, axis=1)
        assert away[-1] >= away.max() - 0.01, f"frame {i}: the path comes back to {away[-1]:.2f} m from {away.max():.2f}"
    lengths = [float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum()) for path, _, _ in frames[15:]]
    assert min(lengths) >= 0.4, f"frames {[15 + i for i, m in enumerate(lengths) if m < 0.4]}: a path under 0.4 m"


@pytest.mark.parametrize("name", ["t-junction-8-v0.5-f250.npz", "mix-7-v0.5-f115.npz"])
def test_the_turn_chosen_at_a_t_is_kept(name: str) -> None:
    """Turning left at a T from its stem, the path keeps to the left branch until the vehicle is round. Two ways it
    swung onto the right one, and the vehicle flew it:

    - t-junction-8: the bar's right half, leaving the view across its near corner, was cut at a slant and narrowed
      like a hairpin's fold; it was taken for one, its way for the fold's leg back (no branching point, so the
      choice made was not asked);
    - mix-7 (dashed): over the gap before the T, the trace across the bar's first dash ended there; the memory of
      the turn did not dispute it, measured from under the vehicle over bare floor, and was lost."""
    frames = replay(name)
    assert [choice for _, _, choice in frames if choice] == ["left"], "the T is decided once, left (its plan)"
    decided = next(i for i, (_, _, choice) in enumerate(frames) if choice)
    for i, (path, end, _) in enumerate(frames[decided:], start=decided):
        assert end != "end", f"frame {i}: end"
        # Turning left: the path's end lies left of the vehicle (+y), past the bar's line, never on its right half.
        assert path[-1][1] > 0.2, f"frame {i}: the path ends at y = {path[-1][1]:.2f} m"


DOUBLING_BACK_M = 0.15  # a fold taken by mistake goes back along its legs (0.3-0.9 m on these frames before the fix);
# a dash's square end at the view's far edge can leave a hook of up to 11 cm (one frame of this window, 0.12-0.14 m
# on other flights of the corpus before the fix), which is not what these tests are about.


def _doubles_back(path: np.ndarray) -> bool:
    """Whether the path comes back towards the vehicle by more than DOUBLING_BACK_M from the farthest it reaches."""
    if len(path) < 2:
        return False
    away = np.linalg.norm(path, axis=1)
    return bool(away[-1] < away.max() - DOUBLING_BACK_M)


def test_a_dashed_curve_has_no_fold() -> None:
    """A 9.5 cm dashed loop (no hairpin) at 1 m/s: the path never doubles back. The line's width had been taken as
    7.4-8.2 cm: on each frame the skeleton's distance to the paint's edge counted where it still rises towards a
    dash's end. Ordinary dashes were then wider than the line by the fold test's margin, and dashes far ahead passed
    for a hairpin's fold: the path went out and back on 26 of these frames, and on every frame of the corner at
    window frames 101-122, where the memory kept that way back and the vehicle flew the loop backwards."""
    frames = replay("dashed-loop-11-v1-f380.npz")
    back = [i for i, (path, _, _) in enumerate(frames) if _doubles_back(path)]
    assert not back, f"frames {back}: the path doubles back"


HANG_TIMEOUT_S = 120  # generous: the window replays in about 10 s


def test_a_trace_at_a_junction_with_no_way_on_ends() -> None:
    """Lapping a dashed loop whose dashes meet in a junction of the graph (dashed-loop-s31, 0.5 m/s), the trace stood
    at a node whose ways were all taken, and the paint across the gap ahead was that same node's: "on to the
    junction" went nowhere, round and round, and the detector hung at window frame 647 (flight frame 1347)."""

    def hung(*_: object) -> None:
        raise TimeoutError(f"the window did not replay in {HANG_TIMEOUT_S} s: the trace hangs")

    previous = signal.signal(signal.SIGALRM, hung)
    signal.alarm(HANG_TIMEOUT_S)
    try:
        frames = replay("dashed-loop-s31-v0.5-f700.npz")
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
    assert len(frames) == 660 and all(len(path) >= 2 for path, _, _ in frames[640:]), "a frame without a path"


def test_a_choice_made_at_a_dashed_fork_holds_when_a_frame_lacks_the_fork() -> None:
    # mix-s91358, a dashed Y (29 degrees) taken straight: after the decision some frames' graphs lacked the fork (the
    # straight way a stub, the way on across the gap joined from the branch), and their traces went up the branch,
    # 0.30-0.37 m to the left at the path's far end on 12 of the next 29 frames; the vehicle then flew the branch.
    frames = replay("mix-s91358-v0.5-f900.npz")
    decided = [i for i, (_, _, choice) in enumerate(frames) if choice]
    assert [frames[i][2] for i in decided] == ["straight"], "the fork is decided once, straight (its plan)"
    # Up to window frame 79 the inputs are those of the vehicle still flying straight (its yaw within 10 degrees).
    left = {i: round(float(path[-1][1]), 2) for i, (path, _, _) in enumerate(frames[decided[0]:80], start=decided[0])
            if len(path) and path[-1][1] > BRANCH_SIDE_M}
    assert not left, f"frames whose path ends on the branch (its far end's left offset, m): {left}"


BRANCH_SIDE_M = 0.15  # the straight way's far end stays within 0.13 m of the vehicle's axis; the branch's is 0.30 m out


def test_a_decided_dashed_t_stays_a_turn_when_the_view_cuts_its_stem() -> None:
    # mix-s91361, a dashed T turned left (the window's plan is what was left of the track's): braking over it, its
    # stem cut by the view's near border, the T was no fork in the graph, and the trace up the stem ended at the bar:
    # `end` on window frames 40-61, the memory of the turn overwritten, and the vehicle landed at the T.
    frames = replay("mix-s91361-v0.5-f420.npz")
    assert [choice for _, _, choice in frames if choice] == ["left"]
    # Up to window frame 64 the inputs are those of the vehicle arriving over the T (it then hovered and landed).
    for i, (path, end, _) in enumerate(frames[16:65], start=16):
        assert end != "end" and len(path) >= 2, f"frame {i}: {end}"
        assert path[-1][1] > TURNED_LEFT_M, f"frame {i}: the path's far end at {path[-1].round(2)}, not along the bar"


TURNED_LEFT_M = 0.2  # the bar's left arm: the path's far end 0.4-0.6 m to the left; straight on, within 0.1 m


def test_a_slowly_parting_dashed_y_is_decided_once() -> None:
    """dashed-y-plan-left-right (tests/data/tracks/) at 0.5 m/s: the route curves away from a dashed Y's straight
    branch and both lines share one stripe for 0.35 m. The old code met a second node there from the other branch
    and spent the plan's "right" on it (window frame 33), so the real second fork was flown by the default."""
    choices = [choice for _, _, choice in replay("dashed-y-plan-left-right-v0.5-f225.npz") if choice]
    assert choices == ["left"], choices


def test_short_dashes_round_a_bend_are_not_flown_back() -> None:
    """short-dash-s (tests/data/tracks/, 8 cm dashes) at 1.0 m/s: at the end of a bend whose way on the graph lacked,
    a node's only long way out was the bend just flown, and the default (no straight way: the left-most) took it;
    the vehicle flew back to the start. No path may turn back on itself."""
    for i, (path, _, choice) in enumerate(replay("short-dash-s-v1-f130.npz")):
        cos, _ = step_turns(path)
        assert len(cos) == 0 or cos.min() >= MIN_STEP_COS, f"frame {i}: the path turns back ({cos.min():.2f})"
        assert choice != "left", f"frame {i}: a choice of the left-most way on a track without junctions"
