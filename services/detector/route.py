"""The path to follow, frame after frame: where each trace starts, which branch it takes, what is remembered.

:class:`RouteTracker` keeps, between frames, the path it published last in the odometry frame (the world frame of
the frames' capture poses) and the branching points it has met. Each frame it

1. starts the trace (``path.trace``) on the skeleton point nearest to where the remembered path runs under the
   vehicle, in the remembered direction (the first time, or without odometry: the paint nearest under the vehicle,
   the way that leads further ahead), so that at a crossing or beside the other leg of a hairpin it stays on its
   own strand (a trace that ends where the remembered path goes on over paint in view gives way to one started
   further along it);
2. at a branching point takes the branch the route plan names next (``left``, ``straight`` or ``right``, one entry
   per branching point in the order met; with none left: straight where there is a straight branch, else the
   left-most), once the point is well inside the view; a branching point is counted once: it is kept in the
   odometry frame with its incoming direction and the direction taken, and recognised in the next frames; the
   choice holds while it is known: a trace from memory that goes on from it along a branch not taken, or ends at
   it, gives way to one started further along the memory (a frame's graph may lack the fork: dashes, a stem cut by
   the view's border);
3. joins what the camera does not see to what it does: the remembered path from under the vehicle to where this
   frame's trace starts (braking tilts the view forward), and beyond the trace's end where the trace runs out of view
   (a hairpin's continuation), as long as the camera does not see bare floor there; a frame without any trace is
   answered from memory for ``memory_s``;
4. publishes the path from the point nearest under the vehicle forward, resampled every ``spacing_m``.

Without odometry (a frame without a capture pose) nothing is carried between frames except the branching points,
matched by position in the floor frame (the vehicle moves a few centimetres a frame).
"""

from __future__ import annotations

import logging
import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from services.detector.floor import BirdsEye, CapturePose
from services.detector.path import (Branch, BranchingPoint, FoldCues, PathParams, Trace, arc_lengths, build_graph,
                                    fold_vertices, lower_quartile, norms, point_along, row_dots, step_vectors,
                                    trace, unfold, vector_length)

log = logging.getLogger(__name__)

CHOICES = ("left", "straight", "right")
NS_PER_S = 1_000_000_000
WIDTH_FRAMES = 60  # frames over which the line's width is taken


@dataclass(frozen=True)
class RouteParams:
    """route_plan: choices at the branching points in the order met; spacing_m: published point spacing;
    straight_deg: a branch within this of the incoming direction is "straight"; decide_margin_m: a branching point
    is decided once it lies this far inside the view and every branch is seen for min_branch_m (or ends in view);
    match_m / match_deg: a branching point within this distance and incoming direction of a known one is the same;
    forget_s: a known branching point not met for this long is forgotten; memory_s: how long a remembered path
    answers for frames without a trace; behind_m: remembered path kept behind the vehicle."""

    route_plan: tuple[str, ...]
    spacing_m: float
    straight_deg: float
    decide_margin_m: float
    min_branch_m: float
    match_m: float = 0.3
    match_deg: float = 50.0
    forget_s: float = 1.5
    memory_s: float = 0.5
    behind_m: float = 0.3

    def __post_init__(self) -> None:
        for choice in self.route_plan:
            if choice not in CHOICES:
                raise ValueError(f"route_plan: {choice!r} is not one of {', '.join(CHOICES)}")
        if not 0.01 <= self.spacing_m <= 0.2:
            raise ValueError(f"path_spacing_m: {self.spacing_m} outside [0.01, 0.2]")
        if not 0.0 < self.straight_deg < 90.0:
            raise ValueError(f"straight_deg: {self.straight_deg} outside (0, 90)")
        for name in ("decide_margin_m", "min_branch_m", "match_m", "forget_s", "memory_s", "behind_m"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name}: {getattr(self, name)} must be >= 0")


@dataclass
class Junction:
    """A branching point met: where (odometry frame m), the incoming and the chosen direction (rad, odometry
    frame), the choice, its number in the order met, and when it was last seen (ns)."""

    position: np.ndarray
    incoming_rad: float
    chosen_rad: float
    choice: str
    number: int  # 0: no choice (a false branching point of dashed paint)
    seen_ns: int
    others_rad: tuple[float, ...] = ()  # the branches not taken (rad, odometry frame)
    travelled_m: float | None = None  # how far the vehicle had flown when it was decided (None without odometry)


@dataclass(frozen=True)
class Decision:
    """A choice made on this frame: the choice, where (floor frame m), its number (1 = first branching point)."""

    choice: str
    position: tuple[float, float]
    number: int


@dataclass(frozen=True, eq=False)
class RouteResult:
    """path: (N, 2) floor frame m from under the vehicle forward, or None; end: open, end or junction (None without
    a path); seen: this frame's image gave it (False: memory only); decision: a choice made on this frame."""

    path: np.ndarray | None
    end: str | None
    seen: bool
    decision: Decision | None


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


class Frame2D:
    """A planar rigid transform floor frame -> odometry frame (identity without odometry)."""

    def __init__(self, pose: CapturePose) -> None:
        if pose.has_odometry:
            assert pose.x_m is not None and pose.y_m is not None and pose.yaw_rad is not None
            self.yaw = pose.yaw_rad
            self.origin = np.array([pose.x_m, pose.y_m])
        else:
            self.yaw, self.origin = 0.0, np.zeros(2)
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        self.rotation = np.array([[c, -s], [s, c]])

    def to_world(self, points: np.ndarray) -> np.ndarray:
        return np.asarray(points).reshape(-1, 2) @ self.rotation.T + self.origin

    def to_floor(self, points: np.ndarray) -> np.ndarray:
        return (np.asarray(points).reshape(-1, 2) - self.origin) @ self.rotation


def resample(points: np.ndarray, spacing_m: float) -> np.ndarray:
    """(N, 2) polyline -> points every ``spacing_m`` along it (first and last kept)."""
    if len(points) < 2:
        return points.copy()
    along = arc_lengths(points)
    if along[-1] <= 1e-9:
        return points[:1].copy()
    count = max(1, int(math.floor(along[-1] / spacing_m + 1e-9)))
    last = along[-1] - count * spacing_m > 1e-3  # the end is a station of its own
    stations = np.empty(count + 1 + last)
    stations[:count + 1] = np.arange(count + 1) * spacing_m
    stations[count + 1:] = along[-1]
    np.minimum(stations, along[-1], out=stations)
    resampled = np.empty((len(stations), 2))
    resampled[:, 0] = np.interp(stations, along, points[:, 0])
    resampled[:, 1] = np.interp(stations, along, points[:, 1])
    return resampled


def project(points: np.ndarray, point: np.ndarray) -> tuple[int, float, np.ndarray, float]:
    """(segment index, fraction along it, nearest point, distance) of ``point``'s projection on a polyline."""
    if len(points) == 1:
        return 0, 0.0, points[0].copy(), vector_length(points[0] - point)
    start, vec = points[:-1], step_vectors(points)
    lengths2 = np.maximum(row_dots(vec, vec), 1e-12)
    t = np.minimum(np.maximum(row_dots(point - start, vec) / lengths2, 0.0), 1.0)
    nearest = start + t[:, None] * vec
    distance = norms(nearest - point)
    i = int(distance.argmin())
    return i, float(t[i]), nearest[i], float(distance[i])


def cut_at(points: np.ndarray, point: np.ndarray) -> np.ndarray:
    """The polyline from ``point``'s projection on it onward."""
    i, _, nearest, _ = project(points, point)
    return np.concatenate([nearest[None, :], points[i + 1:]])


class BranchChooser:
    """Makes and remembers the choices at branching points (see the module docstring)."""

    def __init__(self, params: RouteParams) -> None:
        self.params = params
        self.junctions: list[Junction] = []
        self.count = 0
        self._plan_used = 0
        self._said_default = False
        self._travelled_m: float | None = None  # the vehicle's flown distance by odometry (None without it)
        self._last_origin: np.ndarray | None = None

    def reset(self) -> None:
        self.junctions.clear()
        self.count = 0
        self._plan_used = 0
        self._travelled_m = None
        self._last_origin = None

    def move_to(self, frame: Frame2D, has_odometry: bool) -> None:
        """Counts the distance flown (once a frame): a branching point met again soon is the same place."""
        if not has_odometry:
            self._travelled_m = self._last_origin = None
            return
        step = 0.0 if self._last_origin is None else vector_length(frame.origin - self._last_origin)
        self._travelled_m = (self._travelled_m or 0.0) + step
        self._last_origin = frame.origin.copy()

    def forget_old(self, stamp_ns: int) -> None:
        limit = round(self.params.forget_s * NS_PER_S)
        self.junctions = [j for j in self.junctions if 0 <= stamp_ns - j.seen_ns <= limit]

    def choose(self, point: BranchingPoint, frame: Frame2D, view: BirdsEye, stamp_ns: int,
               decisions: list[Decision], remembered: np.ndarray | None = None,
               width_m: float | None = None) -> int | None:
        """The branch to take at ``point`` (floor frame), or None while it cannot be decided yet. ``remembered``: the
        remembered path (floor frame, from behind the vehicle), if any; ``width_m``: the line's width, if known."""
        params = self.params
        position = frame.to_world(point.position)[0]
        incoming = _wrap(point.incoming_rad + frame.yaw)
        for junction in self.junctions:
            if (vector_length(junction.position - position) <= params.match_m
                    and abs(_wrap(junction.incoming_rad - incoming)) <= math.radians(params.match_deg)):
                junction.seen_ns = stamp_ns
                if vector_length(junction.position - position) <= JUNCTION_DRIFT_M:
                    junction.position = 0.5 * (junction.position + position)  # follows small odometry drift
                # (Further off it is another node of the same place: in dashed paint, one along a branch, which a
                # trace that missed this frame's fork may reach. Moving the junction there would make that branch
                # pass for the chosen way: ``leaves_against_a_choice``.)
                return _closest(point, junction.chosen_rad - frame.yaw)
        # In dashed paint a junction that parts slowly (a Y whose branch curves away) splits into several nodes a
        # few centimetres apart, and a trace may come to the next one from the other branch (its incoming direction
        # tens of degrees off). Met before the vehicle could have flown round back to it (a loop back across its
        # own approach is some 4 m), it is the same place: its choice holds and no plan entry is used up. (Not
        # so near a false branching point: a real fork may come right after one.)
        if self._travelled_m is not None:
            for junction in self.junctions:
                if (junction.number > 0 and junction.travelled_m is not None
                        and self._travelled_m - junction.travelled_m <= SAME_PLACE_FLOWN_M
                        and vector_length(junction.position - position) <= JUNCTION_PASS_M):
                    junction.seen_ns = stamp_ns
                    return _closest(point, junction.chosen_rad - frame.yaw)
        ways = _ways_on(point, remembered, width_m)
        # A false branching point of dashed paint is no choice: it takes the default's way and uses up no plan
        # entry, but is remembered like a choice (so that its way holds in the following frames).
        real = _offers_a_choice(point, ways)
        # Decided only once every branch can be seen for min_branch_m (beyond the skeleton's trim at the border):
        # until then the trace goes on along the branch the choice would take now, without using up the plan.
        margin_cells = int(round((params.decide_margin_m + params.min_branch_m) / view.cell_m))
        if (not view.seen_at(point.position[None, :], margin_cells)[0]
                or any(b.runs_out_of_view and b.length_m < params.min_branch_m for b in point.branches)):
            return (self._pick(point, ways, peek=True) if real else self._default(point, ways))[0]
        index, choice = self._pick(point, ways) if real else self._default(point, ways)
        if real:
            self.count += 1
        # The ways not taken that a later trace could follow on by mistake, a fork's (a dashed Y's branch): not one
        # that turns off (a T's arms are never traced into from its stem unasked) or back (a hairpin's other leg,
        # where its vertex reads as a branching point, at up to -108 degrees: rounding it is no going against it).
        others = tuple(_wrap(branch.direction_rad + frame.yaw) for i, branch in enumerate(point.branches)
                       if i != index and abs(branch.angle_rad) <= math.radians(ONWARD_MAX_DEG))
        self.junctions.append(Junction(position, incoming, _wrap(point.branches[index].direction_rad + frame.yaw),
                                       choice, self.count if real else 0, stamp_ns, others, self._travelled_m))
        if real:
            decisions.append(Decision(choice, (float(point.position[0]), float(point.position[1])), self.count))
        return index

    def _pick(self, point: BranchingPoint, ways: list[int], peek: bool = False) -> tuple[int, str]:
        """The way to take among ``ways`` (indices into ``point.branches``) and the choice it is."""
        angles = [branch.angle_rad for branch in point.branches]
        log.debug("branching point at %s: branch angles %s deg", point.position.round(2),
                  [round(math.degrees(a)) for a in angles])
        plan = self.params.route_plan
        if self._plan_used < len(plan):
            wanted = plan[self._plan_used]
            self._plan_used += 0 if peek else 1
            if wanted == "left":
                return max(ways, key=lambda i: angles[i]), "left"
            if wanted == "right":
                return min(ways, key=lambda i: angles[i]), "right"
            straightest, off = self._straightest(point, ways)
            if abs(off) > math.radians(self.params.straight_deg) and not peek:
                log.warning("branching point %d: the route plan says straight; the straightest branch is %.0f deg "
                            "off", self.count + 1, math.degrees(off))
            return straightest, "straight"
        if not self._said_default and not peek:
            self._said_default = True
            log.info("branching point %d: %s: straight where a branch goes straight on, else the left-most",
                     self.count + 1, "no route plan" if not plan else "the route plan is used up")
        return self._default(point, ways)

    def _default(self, point: BranchingPoint, ways: list[int]) -> tuple[int, str]:
        """Without a plan: straight where a way goes straight on, else the left-most."""
        straightest, off = self._straightest(point, ways)
        if abs(off) <= math.radians(self.params.straight_deg):
            return straightest, "straight"
        return max(ways, key=lambda i: point.branches[i].angle_rad), "left"

    @staticmethod
    def _straightest(point: BranchingPoint, ways: list[int]) -> tuple[int, float]:
        """The way among ``ways`` nearest straight on, and how far off it lies (rad)."""
        offs = {i: _straight_off(point.branches[i]) for i in ways}
        straightest = min(ways, key=lambda i: abs(offs[i]))
        return straightest, offs[straightest]

    def leaves_against_a_choice(self, points: np.ndarray, frame: Frame2D) -> bool:
        """Whether the polyline ``points`` (floor frame, from the vehicle forward) passes a known branching point and
        goes on along a branch not taken there. In dashed paint a fork may be missing from a frame's graph (its
        straight way a stub pruned as a spur, the way on across a gap joined from the other branch), and a trace
        that meets no branching point there follows whichever branch the graph leads it along. Where the path goes
        is told by the bearing, from the point, of the path a little beyond it (a node's place and a short stretch's
        heading jitter by several degrees)."""
        forks = [junction for junction in self.junctions if junction.others_rad]
        if not forks or len(points) < 2:
            return False  # most frames: no fork is known
        along = arc_lengths(points)
        for junction in forks:
            position = frame.to_floor(junction.position)[0]
            i, t, _, distance = project(points, position)
            if distance > JUNCTION_PASS_M:
                continue
            station = along[i] + t * (along[i + 1] - along[i])
            if along[-1] - station < BEYOND_MIN_M:
                continue  # too little of the way beyond it to tell
            delta = point_along(points, along, min(station + BEYOND_M, along[-1])) - position
            bearing = math.atan2(delta[1], delta[0]) + frame.yaw
            off_chosen = abs(_wrap(bearing - junction.chosen_rad))
            off_other = min(abs(_wrap(bearing - other)) for other in junction.others_rad)
            if off_other + math.radians(BEARING_MARGIN_DEG) < off_chosen:
                return True
        return False

    def known_near(self, point: np.ndarray, frame: Frame2D) -> bool:
        """Whether a known branching point lies within JUNCTION_PASS_M of ``point`` (floor frame). A trace that says
        the paint ends there lost the way on (a T's stem cut by the view's near border is no fork in the graph)."""
        position = frame.to_world(point)[0]
        return any(vector_length(junction.position - position) <= JUNCTION_PASS_M for junction in self.junctions)


def _straight_off(branch: Branch) -> float:
    """How far off straight on a branch lies (rad): over the longer base where it was measured."""
    return branch.angle_rad if branch.straight_off_rad is None else branch.straight_off_rad


def _ways_on(point: BranchingPoint, remembered: np.ndarray | None, width_m: float | None) -> list[int]:
    """The branches of ``point`` that may be taken: not one that turns back over the path flown to it (the
    ``remembered`` path up to the point, ``_came_to``): its point BACK_OVER_M along within BACK_OVER_WIDTHS of the
    line's width of that path (dashes of
    8 cm at 1 m/s: at the end of a bend whose way on the graph lacked, the only long way out of a node was the bend
    flown, 0.6 widths off it, and the default took it; a sharp hairpin's other leg, where its vertex reads as
    a branching point, lies 0.9-1.7 widths off the leg flown). All of them if none is left."""
    back = [abs(branch.angle_rad) > math.radians(BACK_MIN_DEG) for branch in point.branches]
    came = _came_to(remembered, point.position) if any(back) and width_m else None  # most points: none turns back
    if came is None:
        return list(range(len(point.branches)))
    ways = []
    for i, branch in enumerate(point.branches):
        if back[i]:
            reach = min(BACK_OVER_M, branch.length_m)
            probe = point.position + reach * np.array([math.cos(branch.direction_rad), math.sin(branch.direction_rad)])
            if project(came, probe)[3] <= BACK_OVER_WIDTHS * width_m:
                continue
        ways.append(i)
    return ways or list(range(len(point.branches)))


def _came_to(remembered: np.ndarray | None, node: np.ndarray) -> np.ndarray | None:
    """The remembered path (floor frame) up to where it passes ``node``, or up to the vehicle if it does not pass
    within JUNCTION_PASS_M of it (beyond the node the memory may come back: a hairpin's other leg)."""
    if remembered is None or len(remembered) < 2:
        return None
    i, _, nearest, distance = project(remembered, node)
    if distance > JUNCTION_PASS_M:
        i, _, nearest, _ = project(remembered, np.zeros(2))
    return np.vstack([remembered[:i + 1], nearest[None, :]])


def _offers_a_choice(point: BranchingPoint, ways: list[int]) -> bool:
    """Whether two of the ways on from ``point`` go different ways. Where a join across a dash gap lands beside a
    dash's end, the graph has a node whose second way is a stub of 4-11 cm turning back (125-177 degrees) or a few
    centimetres of the same line beside the first (2-11 degrees apart at the node, or 2-7 by the longer base).
    Real forks read 25 degrees apart or more by both, a T's arms about 90; a way back that is longer, or leaves
    the view, may be a line merging from behind."""
    onward = [branch for branch in (point.branches[i] for i in ways)
              if not (abs(branch.angle_rad) > math.radians(BACK_MIN_DEG) and branch.length_m < BACK_STUB_M
                      and not branch.runs_out_of_view)]
    return any(abs(_wrap(a.angle_rad - b.angle_rad)) > math.radians(SAME_WAY_DEG)
               and abs(_straight_off(a) - _straight_off(b)) > math.radians(SAME_WAY_DEG)
               for k, a in enumerate(onward) for b in onward[k + 1:])


BACK_MIN_DEG = 120.0  # a way on that turns further than this from the way in goes back ...
BACK_STUB_M = 0.15  # ... and one that ends within this is a stub of the graph, not a line (no choice)
BACK_OVER_M = 0.15  # ... and one whose point this far along lies on the path flown ...
BACK_OVER_WIDTHS = 0.75  # ... within this many line widths goes back along it
SAME_WAY_DEG = 15.0  # two ways on this near in direction (at the node, or by the longer base) are one
ONWARD_MAX_DEG = 75.0  # a way not taken that turns off further than this is not held against the choice
JUNCTION_DRIFT_M = 0.05  # a known branching point follows a match this near (a node's place jitters by 1-3 cm)
SAME_PLACE_FLOWN_M = 1.5  # a branching point near a known one met within this flight distance is that one
JUNCTION_PASS_M = 0.15  # a path this near a known branching point passes it (a trace may start on a branch beside it)
BEYOND_M = 0.25  # where a path goes from a branching point: its bearing there from the point this far beyond
BEYOND_MIN_M = 0.1  # ... told when at least this much of the path is left beyond the point
BEARING_MARGIN_DEG = 10.0  # nearer a branch not taken than the chosen one by this: the path goes along that branch


def _closest(point: BranchingPoint, direction_rad: float) -> int:
    return min(range(len(point.branches)), key=lambda i: abs(_wrap(point.branches[i].direction_rad - direction_rad)))


@dataclass
class _Memory:
    points_world: np.ndarray  # (N, 2): from behind the vehicle to the end
    end: str
    seen_ns: int  # the last frame whose image gave a trace
    vehicle_index: int = 0  # segment of the vehicle's projection last frame


@dataclass
class RouteTracker:
    """The per-stream state: memory of the path, the branching points met. Call :meth:`update` once per frame."""

    path_params: PathParams
    params: RouteParams
    chooser: BranchChooser = field(init=False)
    _memory: _Memory | None = field(default=None, init=False)
    # The line's width in the last frames: a frame that sees only a sharp hairpin's vertex (both legs in one
    # stripe) sees no single stripe to measure it on. And its width on the paint's ridge, which the fold test
    # measures a wedge against (``FoldCues``).
    _widths: deque[float] = field(default_factory=lambda: deque(maxlen=WIDTH_FRAMES), init=False)
    _ridge_widths: deque[float] = field(default_factory=lambda: deque(maxlen=WIDTH_FRAMES), init=False)

    def __post_init__(self) -> None:
        self.chooser = BranchChooser(self.params)

    def reset(self) -> None:
        self.chooser.reset()
        self._memory = None
        self._widths.clear()
        self._ridge_widths.clear()

    def line_width_m(self) -> float | None:
        """The line's width (m) over the last frames (their lower quartile: a fold widens the paint), or None."""
        return lower_quartile(np.array(self._widths)) if self._widths else None

    def ridge_width_m(self) -> float | None:
        """The line's width on the paint's ridge (m) over the last frames (their lower quartile), or None."""
        return lower_quartile(np.array(self._ridge_widths)) if self._ridge_widths else None

    def reset_memory(self) -> None:
        """Forget the remembered path (the branching points met are kept)."""
        self._memory = None

    def update(self, view: BirdsEye, pose: CapturePose, stamp_ns: int) -> RouteResult:
        frame = Frame2D(pose)
        self.chooser.forget_old(stamp_ns)
        self.chooser.move_to(frame, pose.has_odometry)
        memory = self._memory if pose.has_odometry else None
        if memory is not None and not 0 <= stamp_ns - memory.seen_ns <= round(self.params.memory_s * NS_PER_S):
            memory = self._memory = None
        remembered = None if memory is None else frame.to_floor(memory.points_world)
        origin = np.zeros(2)
        ridge = self.ridge_width_m()
        cues = FoldCues(0.5 * ridge if ridge else None,
                        fold_vertices(remembered) if remembered is not None else np.zeros((0, 2)))
        graph = build_graph(view, self.path_params, self.line_width_m(), cues)
        if graph.line_width_m > 0:
            self._widths.append(graph.line_width_m)
        if graph.ridge_width_m > 0:
            self._ridge_widths.append(graph.ridge_width_m)
        width = self.line_width_m()
        decisions: list[Decision] = []

        def choose(point: BranchingPoint) -> int | None:
            return self.chooser.choose(point, frame, view, stamp_ns, decisions, remembered, width)

        traced = (self._trace_from_memory(view, graph, remembered, choose, width, frame) if remembered is not None
                  else None)
        if traced is None and remembered is None:
            traced = trace(view, graph, origin, 0.0, _wide(self.path_params), choose, width)
        if traced is None:
            if remembered is None:
                self._memory = None
                return RouteResult(None, None, False, None)
            ahead = cut_at(remembered, origin)
            return RouteResult(resample(ahead, self.params.spacing_m), memory.end if memory else "open", False, None)
        points, end = self._join(view, traced, remembered)
        prefix = self._prefix(remembered, points)
        full = unfold(np.concatenate([prefix, points])) if len(prefix) else points
        # The vehicle's place on the path is looked for only up to the start of this frame's trace: further on the
        # path may come back past the vehicle (a hairpin's other leg).
        window = min(len(prefix) + 3, len(full))
        i, _, nearest, _ = project(full[:window], origin)
        ahead = np.concatenate([nearest[None, :], full[i + 1:]])
        behind = _back(full[:i + 1], nearest, self.params.behind_m)
        published = resample(ahead, self.params.spacing_m)
        if pose.has_odometry:
            kept = resample(np.concatenate([behind, ahead]), self.params.spacing_m)
            self._memory = _Memory(frame.to_world(kept), end, stamp_ns)
        return RouteResult(published, end, True, decisions[-1] if decisions else None)

    # -------------------------------------------------------------------------------------------------------------
    def _trace_from_memory(self, view, graph, remembered: np.ndarray, choose, width: float | None,
                           frame: Frame2D) -> Trace | None:
        """Trace from the first remembered point from under the vehicle on that has paint in view nearby (and
        whose trace does not end where the memory goes on over seen paint, if a point further on has one)."""
        i, t, nearest, _ = project(remembered, np.zeros(2))
        ahead = np.concatenate([nearest[None, :], remembered[i + 1:]])  # cut_at(remembered, under the vehicle)
        stations = resample(ahead, 0.05)
        # The way along the memory at a station, over 5 cm either side of it on the whole remembered path (the part
        # behind the vehicle too): over the end of the route what is left ahead is a centimetre, whose direction
        # is noise (the end search then saw the route it had come along as a way on, and flew it back).
        along = arc_lengths(remembered)
        here = along[i] + t * (along[i + 1] - along[i]) if len(remembered) > 1 else 0.0
        # A trace that says the paint ends where the remembered path goes on over paint the camera sees, and that
        # the memory does not take on past its end (as it does past a fold it knew: ``_join``), started wrong (at a
        # fold's vertex the way along the memory points across the stripe; at a T under a vehicle braking over it,
        # on the bar): it is kept only if no station further on gives a trace that goes on. So is one that ends at
        # a known branching point (its stem cut by the view's near border, a T is no fork in the graph).
        disputed = None
        for k in range(0, len(stations)):
            start = stations[k]
            station = here + 0.05 * k
            delta = point_along(remembered, along, station + 0.05) - point_along(remembered, along, station - 0.05)
            direction = math.atan2(delta[1], delta[0]) if vector_length(delta) > 1e-9 else 0.0
            found = trace(view, graph, start, direction, self.path_params, choose, width, cut_at(ahead, start))
            if found is not None:
                entry = found.points[0]  # where the trace meets the paint
                if k > 0:
                    found.points = np.concatenate([ahead_until(ahead, start), found.points])
            # A choice made holds, also just behind the vehicle (the remembered path there goes through it): a
            # station further on may start past a fork this frame's graph lacks.
            if found is not None and self.chooser.leaves_against_a_choice(
                    np.concatenate([remembered[:i + 1], found.points]), frame):
                found = None
            if found is not None:
                if disputed is None:
                    if not ((_ends_against_memory(view, found, ahead, start, entry)
                             and self._join(view, found, remembered)[1] == "end")
                            or (found.end == "end" and self.chooser.known_near(found.points[-1], frame))):
                        return found
                    disputed = found
                elif found.end != "end":
                    return found
            if k * 0.05 > 0.6:
                break
        return disputed

    def _join(self, view: BirdsEye, traced: Trace, remembered: np.ndarray | None) -> tuple[np.ndarray, str]:
        points, end = traced.points, traced.end
        if end not in ("open", "end") or remembered is None or len(remembered) < 2:
            return points, end
        i, _, nearest, distance = project(remembered, points[-1])
        if distance > 0.08 or i >= len(remembered) - 2:
            return points, end
        arrival = np.vstack([remembered[max(i - 3, 0):i + 1], nearest[None, :]]) if _length(points) < 0.05 else points
        if end == "end" and not _turns_back(arrival, remembered[i + 1:]):
            # Where the paint ends in view, the memory is taken on only where it knew a fold there (over a sharp
            # hairpin's vertex the camera may see too little of the legs' wedge to tell it from an end).
            return points, end
        extra = []
        cells = view.nearest_cells(remembered[i + 1:])
        rows, cols = view.paint.shape
        for point, (r, c) in zip(remembered[i + 1:], cells):
            if 0 <= r < rows and 0 <= c < cols and view.seen[r, c] and not _paint_near(view, r, c):
                break  # the camera sees bare floor where the memory says paint: the memory is wrong there
            extra.append(point)
        else:
            end = self._memory.end if self._memory is not None else "open"
        if extra:
            points = np.vstack([points, np.array(extra)])
        return points, end

    @staticmethod
    def _prefix(remembered: np.ndarray | None, points: np.ndarray) -> np.ndarray:
        """The remembered path up to where this frame's path starts (empty if that start is not on it)."""
        if remembered is None or len(remembered) < 2:
            return np.zeros((0, 2))
        i, _, nearest, distance = project(remembered, points[0])
        if distance > 0.1:
            return np.zeros((0, 2))
        return np.concatenate([remembered[:i + 1], nearest[None, :]])[:-1]


FOLD_BACK_M = 0.15  # a remembered way on that comes back this far behind a trace's end: a fold the memory knew


def _length(points: np.ndarray) -> float:
    return float(norms(step_vectors(points)).sum()) if len(points) > 1 else 0.0


def _turns_back(points: np.ndarray, rest: np.ndarray) -> bool:
    """Whether the remembered way on ``rest`` beyond the end of ``points`` (the way there: the trace, or the memory
    when the trace is a point) comes back past that end (a fold)."""
    if len(points) < 2 or len(rest) < 2:
        return False
    tail = points[-min(len(points), 4):]
    heading = tail[-1] - tail[0]
    if vector_length(heading) < 1e-6:
        return False
    heading = heading / vector_length(heading)
    return bool(np.min((rest - points[-1]) @ heading) < -FOLD_BACK_M)


MEMORY_GOES_ON_M = 0.15  # a trace's end is disputed where the remembered path goes on this far


def _ends_against_memory(view: BirdsEye, traced: Trace, ahead: np.ndarray, start: np.ndarray,
                         entry: np.ndarray) -> bool:
    """Whether ``traced`` (floor m, started at ``start``) ends in view (``end``), without a branching point on its
    way, where the remembered path ``ahead`` (floor m, from under the vehicle on) goes on for MEMORY_GOES_ON_M or
    more: over paint the camera sees from the trace's end, or, for a trace that only crossed the paint at its start
    (``crossed``: it follows no line), from the start (or, where the start is over bare floor, from where the trace
    meets the paint, ``entry``) without the camera seeing bare floor where it runs."""
    if traced.end != "end" or traced.branching or len(ahead) < 2:
        return False
    if traced.crossed:
        # A start in a dash's gap sees bare floor at once: the memory is then measured from the paint the trace met
        # (mix-7: over the gap before a dashed T, the trace across the bar's first dash was taken for the line's
        # end, and the memory of the turn it had chosen was lost).
        run = _memory_run_m(view, cut_at(ahead, start), seen_paint=False)
        if run < MEMORY_GOES_ON_M:
            run = _memory_run_m(view, cut_at(ahead, entry), seen_paint=False)
        if run >= MEMORY_GOES_ON_M:
            return True
    return _memory_run_m(view, cut_at(ahead, traced.points[-1]), seen_paint=True) >= MEMORY_GOES_ON_M


def _memory_run_m(view: BirdsEye, points: np.ndarray, seen_paint: bool, step_m: float = 0.01) -> float:
    """How far (m) the polyline ``points`` runs from its start before the camera sees bare floor on it (with
    ``seen_paint``: before it leaves the paint the camera sees, its view included)."""
    cells = view.nearest_cells(resample(points, step_m))
    rows, cols = view.paint.shape
    run = 0  # the points from the start on that pass, up to the first that does not
    for r, c in cells:
        seen = 0 <= r < rows and 0 <= c < cols and bool(view.seen[r, c])
        if (seen and not _paint_near(view, r, c, radius=1)) or (seen_paint and not seen):
            break
        run += 1
    return max(run - 1, 0) * step_m


def _back(points: np.ndarray, end: np.ndarray, length_m: float) -> np.ndarray:
    """The last ``length_m`` of the polyline ``points`` + ``end``, without ``end`` itself."""
    full = np.concatenate([points, end[None, :]])
    steps = norms(step_vectors(full))
    from_end = np.concatenate([steps[::-1].cumsum()[::-1], [0.0]])
    keep = from_end <= length_m
    return full[keep][:-1]


def _paint_near(view: BirdsEye, r: int, c: int, radius: int = 3) -> bool:
    rows, cols = view.paint.shape
    return bool(view.paint[max(r - radius, 0):min(r + radius + 1, rows), max(c - radius, 0):min(c + radius + 1, cols)].any())


def ahead_until(ahead: np.ndarray, point: np.ndarray) -> np.ndarray:
    """The polyline ``ahead`` from its start up to (not including) ``point``'s projection."""
    i, _, nearest, _ = project(ahead, point)
    return np.concatenate([ahead[:i + 1], nearest[None, :]])[:-1]


def _wide(params: PathParams) -> PathParams:
    """The first trace of a stream looks further for paint under the vehicle."""
    return PathParams(params.gap_m, params.spur_m, params.cluster_m, params.branch_probe_m,
                      max(params.start_radius_m, 0.6), params.max_length_m)
