"""The line as a path on the floor: the skeleton of the bird's-eye paint, traced from under the vehicle forward.

Input: a :class:`~services.detector.floor.BirdsEye` (the cleaned colour mask on a floor grid of about 1 cm).
Output: a :class:`Trace`, ordered (N, 2) points in metres in the floor frame (the yaw-aligned body frame at capture:
x forward, y left, origin under the body centre), why it stops, and the branching points it went through.

1. Skeleton (scikit-image's ``skeletonize``) of the paint after a one-cell closing, so that a stripe becomes its
   centreline whatever its width.
2. Graph: skeleton pixels with three or more neighbours are junction pixels (but for the fork a stripe cut by the
   view's border ends in); those within ``cluster_m`` of each other form one node (an X crossing's skeleton has
   two junctions close together: one branching point). The rest splits into chains, each an ordered list of
   pixels whose two ends touch a node or end freely.
3. Spurs: a chain that ends freely and is shorter than ``spur_m`` is dropped (the fork a square end or a sharp
   corner leaves in a skeleton), unless it is a fold (a sharp hairpin's vertex) or a stripe of the line's width up
   to a gap (an arm of a dashed junction); a node left with two chains is a mere joint.
4. Gaps: from each chain's end (or through the node it ends at) the paint straight ahead across a gap of up to
   ``gap_m``, if it is another piece, is joined to its skeleton by a chain of its own, at a node, at a chain's end
   or at a point of a chain, which becomes a node. A dashed line is so one strand, and a dashed junction, whose
   dashes' gaps cut it apart (a stem that stops short of its bar, a branch that meets the route in a gap of it, a
   crossing's arms that end a few centimetres past it), is a branching point again.
5. Trace: from the chain point nearest the start point, along the start direction, chain after chain: a joint is
   passed through; at a branching point (three or more chains) the ``choose`` callback picks one or says "not yet"
   (the trace stops there: ``junction``; also while, at a dashed junction with no way straight on, a way straight on
   across a gap may lie beyond the view); a free end is extended to where the paint ends, then joined across a gap
   of up to ``gap_m`` to the paint straight ahead (dashes whose ends the joins missed, a stop bar across the line;
   onto a stripe running across, its sides are the ways on), else the trace stops: ``end`` if the floor beyond is
   in view, ``open`` if it is not. A trace that starts beside a node is kept only if it runs along the remembered
   path it is given (there the nearest chain may be the wrong way out of the node).

Everything here is pure numpy/OpenCV/scikit-image; the branch choice and the memory of earlier frames live in
``route.py``.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import cv2
import numpy as np
from skimage.morphology import skeletonize

from services.detector.floor import BirdsEye

FREE = -1  # a chain end that touches no node
SPUR_WIDTHS = 2.0  # freely ending chains shorter than this many line widths are spurs
NEIGHBOURS_8 = ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1))


def norms(vectors: np.ndarray) -> np.ndarray:
    """(N, 2) -> (N,) lengths: the values of np.linalg.norm(vectors, axis=1), with less overhead per call."""
    x, y = vectors[:, 0], vectors[:, 1]
    return np.sqrt(x * x + y * y)


def row_dots(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, 2), (N, 2) -> (N,) each row's dot product: the values of np.einsum("ij,ij->i", a, b), with less overhead per
    call."""
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1]


def lower_quartile(values: np.ndarray) -> float:
    """The values' 25th percentile: the value of ``np.quantile(values, 0.25)`` (its linear method, to the bit, for
    float32 and float64), for a fraction of its cost per call (one partition)."""
    values = np.asarray(values)
    count = len(values)
    position = 0.25 * (count - 1)  # exact in binary: the weight below is 0, 0.25, 0.5 or 0.75
    below = int(position)
    above = min(below + 1, count - 1)
    ordered = np.partition(values, (below, above)) if count > 1 else values
    low, high = ordered[below], ordered[above]
    weight = position - below
    # np.quantile's interpolation, which counts from the nearer neighbour
    value = high - (high - low) * (1.0 - weight) if weight >= 0.5 else low + (high - low) * weight
    return float(values.dtype.type(value))


def median(values: np.ndarray) -> float:
    """The values' median: the value of ``np.median(values)`` (to the bit, for float32 and float64), for a fraction
    of its cost per call (one partition); ``values`` not empty."""
    values = np.asarray(values)
    half = len(values) // 2
    if len(values) % 2:
        return float(np.partition(values, half)[half])
    ordered = np.partition(values, (half - 1, half))
    # np.median's mean of the middle two, in the values' own precision
    return float((ordered[half - 1] + ordered[half]) / values.dtype.type(2))


def step_vectors(points: np.ndarray) -> np.ndarray:
    """(N, 2) polyline -> (N - 1, 2) steps from each point to the next (np.diff along axis 0)."""
    return points[1:] - points[:-1]


def arc_lengths(points: np.ndarray) -> np.ndarray:
    """(N, 2) polyline -> (N,) distance along it from its first point to each point (0 first)."""
    along = np.empty(max(len(points), 1))  # [0.0] for no points too
    along[0] = 0.0
    np.cumsum(norms(step_vectors(points)), out=along[1:])
    return along


def point_along(points: np.ndarray, along: np.ndarray, station: float) -> np.ndarray:
    """(2,) the point of the polyline ``points`` at ``station`` m along it (``along``: its ``arc_lengths``),
    clamped to its ends."""
    station = min(max(station, 0.0), float(along[-1]))
    return np.array([np.interp(station, along, points[:, 0]), np.interp(station, along, points[:, 1])])


def vector_length(vector: np.ndarray) -> float:
    """The length of a (2,) vector: the value of np.linalg.norm(vector), with less overhead per call."""
    x, y = vector.tolist()
    return math.sqrt(x * x + y * y)


def row_gradient(points: np.ndarray) -> np.ndarray:
    """(N, 2), N >= 2 -> (N, 2): the values of np.gradient(points, axis=0) (central differences inside, one-sided at
    the ends), with less overhead per call."""
    gradient = np.empty_like(points)
    gradient[1:-1] = (points[2:] - points[:-2]) / 2.0
    gradient[0] = points[1] - points[0]
    gradient[-1] = points[-1] - points[-2]
    return gradient


@dataclass(frozen=True)
class PathParams:
    """gap_m: longest gap in the paint that is bridged; spur_m: freely ending skeleton chains shorter than this are
    dropped; cluster_m: junction pixels closer than this are one branching point; branch_probe_m: how far along a
    branch its direction is measured; start_radius_m: the trace starts only at a skeleton point this close to the
    start point; max_length_m: longest trace."""

    gap_m: float
    spur_m: float
    cluster_m: float
    branch_probe_m: float
    start_radius_m: float
    max_length_m: float = 6.0

    def __post_init__(self) -> None:
        for name in ("gap_m", "spur_m", "cluster_m", "branch_probe_m", "start_radius_m", "max_length_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: {getattr(self, name)} must be > 0")


@dataclass(frozen=True, eq=False)
class Chain:
    """A run of skeleton points between two ends: points (N, 2) floor m; start/end: node id or FREE."""

    points: np.ndarray
    start: int
    end: int

    @functools.cached_property
    def length_m(self) -> float:
        return _length(self.points)

    @functools.cached_property
    def tangents(self) -> tuple[np.ndarray, np.ndarray]:
        """((N, 2) tangents (np.gradient along the chain), (N,) their lengths, at least 1e-9); N >= 2."""
        tangents = row_gradient(self.points)
        return tangents, np.maximum(norms(tangents), 1e-9)


@dataclass(frozen=True, eq=False)
class FoldCues:
    """What tells a sharp hairpin's fold from other paint, from more than one frame: ``half_width_m``, the line's
    half-width on the paint's ridge, which a fold's wedge must exceed (None: this frame's); ``vertices`` (K, 2)
    floor m, the folds the remembered path went round, where a wedge is kept at less excess (``_fold_excess_m``)."""

    half_width_m: float | None = None
    vertices: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))

    def reference_m(self, half_width: float) -> float:
        """The half-width (m) a fold's wedge is measured against: the cues' own, else ``half_width``."""
        return self.half_width_m if self.half_width_m else half_width


@dataclass(frozen=True, eq=False)
class Graph:
    """Skeleton graph: chains, node centres (K, 2) floor m, and the chains at each node (chain index, which end)."""

    chains: list[Chain]
    nodes: np.ndarray
    node_chains: list[list[tuple[int, bool]]]  # per node: (chain index, True if the chain's start is at the node)
    line_width_m: float = 0.0  # the paint's width where it is one stripe (a low quantile over the skeleton)
    gaps: frozenset[int] = frozenset()  # the chains that join the paint across a gap (``_join_gaps``)
    fold_cues: FoldCues = field(default_factory=FoldCues)  # what the fold tests measured against
    ridge_width_m: float = 0.0  # the paint's width on its ridge (``_on_ridge``), where it is one stripe


@dataclass(frozen=True)
class Branch:
    """One way out of a branching point: its direction (rad, floor frame), its angle from the incoming direction
    (rad, + = left), its visible length (m), and whether it leaves the view within that length."""

    direction_rad: float
    angle_rad: float
    length_m: float
    runs_out_of_view: bool
    # How far off straight on the branch lies, over a longer base than ``angle_rad``: the bearing of its point
    # STRAIGHT_CHORD_M along, seen from the way in STRAIGHT_BACK_M before the node, against the way in before that
    # (None: not measured; ``angle_rad`` stands for it). Where two lines part at a narrow angle (a Y), the skeleton
    # forks off the line's middle and bends into the fork, so the last few centimetres either side of the node
    # point off the line by 15-25 degrees: a "straight" judged there took the branch (mix-s91363).
    straight_off_rad: float | None = None


@dataclass(frozen=True)
class BranchingPoint:
    """A node the trace reached with more than one way on: where (floor m), the incoming direction, the ways out."""

    position: np.ndarray
    incoming_rad: float
    branches: tuple[Branch, ...]


Choose = Callable[[BranchingPoint], "int | None"]  # index of the branch to take, or None: not decided yet


@dataclass(eq=False)
class Trace:
    """points (N, 2) floor m, ordered from the start forward; end: open, end or junction; branching: the points the
    trace went through (with the index of the branch taken) or stopped at (index None, the last one); crossed: it
    followed no chain, only crossed the paint at its start (the chain there runs across the start direction) to
    where it ends (``end``)."""

    points: np.ndarray
    end: str
    branching: list[tuple[BranchingPoint, int | None]] = field(default_factory=list)
    crossed: bool = False


# ---------------------------------------------------------------------------------------------------------------
# The graph


def skeleton(paint: np.ndarray) -> np.ndarray:
    """(R, C) bool paint -> (R, C) bool one-pixel skeleton (after closing one-cell holes and notches)."""
    closed = cv2.morphologyEx(paint.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
    return skeletonize(closed.astype(bool))


def build_graph(view: BirdsEye, params: PathParams, line_width_m: float | None = None,
                fold_cues: FoldCues | None = None) -> Graph:
    """The skeleton graph of the view's paint, spurs dropped (not a fold's stripe: ``line_width_m``, the line's
    width where known better than from this frame alone, and ``fold_cues`` tell a fold from a spur)."""
    fold_cues = FoldCues() if fold_cues is None else fold_cues
    radius = max(1, int(round(params.cluster_m / view.cell_m / 2)))
    # Everything below is local (a closing, a 3x3 thinning, a dilation by ``radius``, distances inside the paint):
    # on the paint's bounding box with a bare margin wider than all of them it is the same as on the whole grid.
    window = view.paint_window(radius + 3)
    if window is None:
        return Graph([], np.zeros((0, 2)), [], fold_cues=fold_cues)
    row0, row1, col0, col1 = window
    paint = view.paint[row0:row1, col0:col1]
    origin = np.array([row0, col0])
    # The skeleton of the closed paint on its own tighter window (the thinning removes only paint): this window's.
    skel = np.zeros(paint.shape, bool)
    (top, bottom, left, right), closed = _closed_paint(view)
    skel[top - row0:bottom - row0, left - col0:right - col0] = skeletonize(closed.astype(bool))
    skel_u8 = skel.astype(np.uint8)
    # Each pixel's count of skeleton pixels in its 3 x 3 box (an unnormalised box filter: exact sums), less its own.
    neighbours = cv2.boxFilter(skel_u8, -1, (3, 3), normalize=False, borderType=cv2.BORDER_CONSTANT) - skel_u8
    distance = cv2.distanceTransform(paint.astype(np.uint8), cv2.DIST_L2, 3)
    junction = skel & (neighbours >= 3)
    junction &= ~_cut_forks(view, junction, distance, origin)
    if junction.any():
        disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
        node_area = cv2.dilate(junction.astype(np.uint8), disk) > 0
        count, labels = cv2.connectedComponents(node_area.astype(np.uint8), connectivity=8)
    else:
        node_area = np.zeros_like(skel)
        count, labels = 1, np.zeros(skel.shape, np.int32)
    node_ids = labels - 1  # -1 outside every node
    nodes = np.zeros((count - 1, 2))
    for node in range(count - 1):
        rc = np.argwhere(junction & (node_ids == node))
        if len(rc) == 0:
            rc = np.argwhere(node_ids == node)
        nodes[node] = view.to_floor((rc + origin).mean(axis=0, keepdims=True))[0]
    rest = skel & ~node_area
    chains = [chain for chain in _chains(rest, node_ids, view, origin) if len(chain.points) >= 2]
    # The line's width: twice the median distance from the skeleton to the paint's edge. A sharp corner's skeleton
    # has a spur into the corner up to about twice the width long (a hairpin of 150 degrees: 1.6 widths).
    width_m = 2.0 * median(distance[skel]) * view.cell_m if skel.any() else 0.0
    spur_m = max(params.spur_m, SPUR_WIDTHS * width_m)
    chains = _without_cut_slivers(chains, view, spur_m)
    # Where two legs of the line lie side by side (a sharp hairpin's vertex) the paint is wider than the line: the
    # line's own width is the lower quartile of the skeleton's distance to the edge, off the view's border (which cuts).
    inner = skel & view.seen_at_cells(BORDER_TRIM_CELLS, window)
    inner = _off_skeleton_ends(inner, skel & (neighbours == 1), distance)
    stripe_m = 2.0 * lower_quartile(distance[inner]) * view.cell_m if inner.any() else width_m
    # A fold's excess width is measured against the width on the paint's ridge alone: the low quantile above also
    # counts where the distance still rises towards a dash's end, and reads short dashes short enough (a 9.5 cm
    # dashed line as 7.4-8.2 cm) that ordinary dashes far ahead passed for a fold's wedge (dashed-loop-11 was flown
    # backwards). The rest of the geometry keeps the low quantile it was built and flown with.
    ridge = _on_ridge(inner, distance)
    ridge_m = 2.0 * lower_quartile(distance[ridge]) * view.cell_m if ridge.any() else stripe_m
    if fold_cues.half_width_m is None:
        fold_cues = FoldCues(0.5 * ridge_m, fold_cues.vertices)
    fold_half_width = 0.5 * (line_width_m if line_width_m else stripe_m)
    graph = _prune(chains, nodes, params, view, spur_m, fold_half_width, fold_cues)
    graph = _join_gaps(view, graph, params, _stub_reach_m(params, fold_half_width), fold_half_width)
    return Graph(graph.chains, graph.nodes, graph.node_chains, stripe_m, graph.gaps, fold_cues, ridge_m)


CUT_FORK_SLACK_CELLS = 2  # a skeleton fork this much nearer the view's border than the paint's edge (or less) is a cut's


def _cut_forks(view: BirdsEye, junction: np.ndarray, distance: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """(R, C) bool, of a window of the grid whose first cell is the grid's cell ``origin``: the junction pixels
    where the skeleton forks only because the view's border cuts the paint. A stripe cut square by the border ends
    in a fork half its width in, as near the border as the paint's sides (``distance``: each cell's distance to the
    paint's edge, cells); a fork that is a node there makes the stripe a branching point's short branch, or, where
    its node takes in what is left of the stripe, loses the stripe (a T's stem under a vehicle braking over it)."""
    cut = np.zeros_like(junction)
    if not junction.any():
        return cut  # most frames: a stripe's skeleton without a fork (np.argwhere costs more than this look)
    rc = np.argwhere(junction)
    margins = np.ceil(distance[rc[:, 0], rc[:, 1]]).astype(int) + CUT_FORK_SLACK_CELLS
    near_border = ~view.seen_at(view.to_floor((rc + origin).astype(float)), margin_cells=margins)
    cut[rc[near_border, 0], rc[near_border, 1]] = True
    return cut


def _without_cut_slivers(chains: list[Chain], view: BirdsEye, spur_m: float) -> list[Chain]:
    """The chains without what the view's border leaves of a stripe it cuts: chains ending freely at both ends,
    shorter than ``spur_m``, that end beside another chain (a cut fork's prong: where the fork is no node, the walk
    takes one prong on as the stripe's end and leaves the other as a chain of its own) or lie wholly within the
    border's trim (a sliver of paint whose skeleton says nothing of the line's way)."""
    short = [i for i, chain in enumerate(chains)
             if chain.start == FREE and chain.end == FREE and chain.length_m < spur_m]
    if not short:
        return chains
    points = np.vstack([chain.points for chain in chains])
    owner = np.repeat(np.arange(len(chains)), [len(chain.points) for chain in chains])
    # Which short chains have a point inside the border's trim: one look at all their points.
    inside = view.seen_at(np.vstack([chains[i].points for i in short]), margin_cells=BORDER_TRIM_CELLS + 2)
    in_view = np.logical_or.reduceat(inside, np.cumsum([0] + [len(chains[i].points) for i in short[:-1]])).tolist()
    dropped = set()
    for i, seen in zip(short, in_view):
        chain = chains[i]
        if not seen:
            dropped.add(i)
            continue
        others = points[owner != i]
        if len(others) and float(np.min(norms(np.vstack([others - chain.points[0], others - chain.points[-1]])))) \
                <= 2.0 * view.cell_m:
            dropped.add(i)
    return [chain for i, chain in enumerate(chains) if i not in dropped]


def _off_skeleton_ends(inner: np.ndarray, ends: np.ndarray, distance: np.ndarray) -> np.ndarray:
    """The skeleton cells ``inner`` less those within the paint's half-width (the median distance to its edge, in
    cells) of a skeleton end ``ends``: there the skeleton runs into a square end and its distance to the edge falls
    to nothing. Over a long line that is a small share of the skeleton; over a short dash, the only paint in view
    taking off, a third of it (a 8.5 cm dash measured 6.2 cm wide and its end passed for a hairpin's fold).
    Unchanged when too little would be left."""
    if not ends.any() or not inner.any():
        return inner
    reach = int(round(median(distance[inner])))
    if reach < 1:
        return inner
    disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * reach + 1, 2 * reach + 1))
    body = inner & (cv2.dilate(ends.astype(np.uint8), disk) == 0)
    return body if np.count_nonzero(body) >= 2 * reach else inner


RIDGE_SLACK_CELLS = 0.5  # a skeleton cell within this of the largest distance around it lies on the paint's ridge


def _on_ridge(inner: np.ndarray, distance: np.ndarray) -> np.ndarray:
    """The skeleton cells ``inner`` whose distance to the paint's edge is (within RIDGE_SLACK_CELLS) the largest in
    their 3 x 3 neighbourhood: along a stripe the distance is level, set by its sides; where it still rises towards
    a neighbour the skeleton runs into an end or a cut (a dash's end, a sliver the view's border leaves), and the
    distance there is not the line's half-width (7.5 cm dashes taking off measured 3.8-5.7 cm). Unchanged when too
    little would be left."""
    if not inner.any():
        return inner
    largest = cv2.dilate(distance, np.ones((3, 3), np.uint8))
    ridge = inner & (largest - distance <= RIDGE_SLACK_CELLS)
    return ridge if np.count_nonzero(ridge) >= max(4, np.count_nonzero(inner) // 4) else inner


# Neighbour order for walking a chain: the four edge neighbours first, then the diagonals (a staircase would
# otherwise skip a pixel and leave it as a chain of its own), each group in NEIGHBOURS_8's order.
WALK_ORDER = tuple(sorted(NEIGHBOURS_8, key=lambda d: abs(d[0]) + abs(d[1])))


def _chains(rest: np.ndarray, node_ids: np.ndarray, view: BirdsEye, origin: np.ndarray) -> list[Chain]:
    """Ordered pixel chains of the skeleton outside the nodes, with the node (or FREE) at each end; ``rest`` and
    ``node_ids`` are a window of the view's grid whose first cell is the grid's cell ``origin`` (row, col)."""
    rows, cols = rest.shape
    pixels = np.argwhere(rest)  # (P, 2) row-major: pixel i is before pixel j iff (r, c) sorts before
    count = len(pixels)
    if count == 0:
        return []
    # On grids padded by one cell, a neighbour is a fixed step in the flattened index: one gather per table.
    width = cols + 2
    flat = (pixels[:, 0] + 1) * width + pixels[:, 1] + 1
    index = np.full((rows + 2) * width, -1, np.int64)
    index[flat] = np.arange(count)
    # table[i]: the indices of pixel i's skeleton neighbours in WALK_ORDER (-1: none there).
    table = index[flat[:, None] + np.array([dr * width + dc for dr, dc in WALK_ORDER])]
    present = table >= 0
    ends = np.flatnonzero(np.count_nonzero(present, axis=1) <= 1).tolist()
    # Each pixel's neighbours first (still in WALK_ORDER), then the -1s: the walk stops at the first -1.
    neighbour_rows = np.take_along_axis(table, np.argsort(~present, axis=1, kind="stable"), axis=1).tolist()
    visited = [False] * count

    def walk(first: int) -> list[int]:
        ordered, current = [first], first
        visited[first] = True
        while True:
            for j in neighbour_rows[current]:
                if j < 0:
                    return ordered  # no neighbour left unvisited
                if not visited[j]:
                    break
            else:
                return ordered
            current = j
            ordered.append(current)
            visited[current] = True

    chains = []
    for first in ends:
        if not visited[first]:
            chains.append(walk(first))
    if sum(len(ordered) for ordered in chains) < count:
        for first in range(count):  # what is left are loops without an end
            if not visited[first]:
                chains.append(walk(first))
    # Each chain's two end pixels: the first node among their neighbours, in NEIGHBOURS_8's order, or FREE.
    padded_nodes = np.full((rows + 2, width), -1, np.int64)
    padded_nodes[1:-1, 1:-1] = node_ids
    node_steps = np.array([dr * width + dc for dr, dc in NEIGHBOURS_8])
    end_pixels = np.array([(ordered[0], ordered[-1]) for ordered in chains]).ravel()
    around = padded_nodes.ravel()[flat[end_pixels][:, None] + node_steps]
    touching = np.where((around >= 0).any(axis=1), around[np.arange(len(around)), np.argmax(around >= 0, axis=1)],
                        FREE).reshape(-1, 2).tolist()
    floor_points = view.to_floor((pixels + origin).astype(float))
    return [Chain(points, start, end) for points, (start, end) in zip(_smoothed(floor_points, chains), touching)]


def _smoothed(points: np.ndarray, chains: list[list[int]], window: int = 5) -> list[np.ndarray]:
    """Each chain (indices into the (P, 2) ``points``) as its points' moving average along it (ends kept; a chain of
    ``window`` points or fewer as it is), taking the skeleton's one-cell staircase out: the values of
    ``np.convolve(column, np.ones(window) / window, "valid")`` on each column padded with copies of its end points,
    for all chains in one pass."""
    half, weight = window // 2, 1.0 / window
    long = [ordered for ordered in chains if len(ordered) > window]
    smooth = None
    if long:
        # Every chain padded by its end points, end to end: a sum over a window never mixes two chains' points.
        index: list[int] = []
        for ordered in long:
            index += [ordered[0]] * half + ordered + [ordered[-1]] * half
        padded = points[index]
        count = len(padded) - 2 * half
        smooth = weight * padded[:count]
        for k in range(1, window):
            smooth += weight * padded[k:k + count]
    result, start = [], 0
    for ordered in chains:
        if len(ordered) <= window:
            result.append(points[ordered])
            continue
        assert smooth is not None
        chain = smooth[start:start + len(ordered)]
        chain[0], chain[-1] = points[ordered[0]], points[ordered[-1]]
        result.append(chain)
        start += len(ordered) + 2 * half
    return result


def _merge_nodes(chains: list[Chain], nodes: np.ndarray, params: PathParams) -> tuple[list[Chain], np.ndarray]:
    """Nodes joined by a chain shorter than ``cluster_m`` become one (an X crossing at an angle has two skeleton
    junctions a few centimetres apart); that chain goes."""
    parent = list(range(len(nodes)))

    def root(node: int) -> int:
        while parent[node] != node:
            parent[node] = parent[parent[node]]
            node = parent[node]
        return node

    kept = []
    for chain in chains:
        if chain.start != FREE and chain.end != FREE and chain.length_m < params.cluster_m:
            parent[root(chain.start)] = root(chain.end)
        else:
            kept.append(chain)
    roots = sorted({root(n) for n in range(len(nodes))})
    index = {r: i for i, r in enumerate(roots)}
    merged = np.array([nodes[[n for n in range(len(nodes)) if root(n) == r]].mean(axis=0) for r in roots]) \
        if roots else np.zeros((0, 2))

    def renumber(end: int) -> int:
        return FREE if end == FREE else index[root(end)]

    return [Chain(c.points, renumber(c.start), renumber(c.end)) for c in kept], merged


def _prune(chains: list[Chain], nodes: np.ndarray, params: PathParams, view: BirdsEye, spur_m: float,
           fold_half_width: float, fold_cues: FoldCues) -> Graph:
    """Merge close nodes, drop spurs (short chains with a free end at a node, inside the view: one that ends at the
    edge of the view is a branch leaving it, one that is a fold is a sharp hairpin's vertex); list each node's
    chains."""
    chains, nodes = _merge_nodes(chains, nodes, params)
    free_ends = [c.points[-1] if c.end == FREE else c.points[0] for c in chains]
    at_border = view.seen_at(np.array(free_ends), margin_cells=BORDER_TRIM_CELLS + 2) if chains else np.zeros(0, bool)
    leaving = {id(c) for c, inside in zip(chains, at_border) if not inside}
    for chain in chains:
        if (chain.start == FREE) != (chain.end == FREE) and chain.length_m < spur_m and fold_half_width > 0 \
                and len(chain.points) >= 3:
            points = chain.points if chain.end == FREE else chain.points[::-1]
            tip = _paint_end(view, points[-1], _heading(points, at_end=True, reach_m=0.1), reach_m=params.spur_m)
            if _wedge(view, points, tip, fold_half_width, fold_cues) is not None \
                    or _is_stripe_stub(view, points, tip, fold_half_width, params):
                leaving.add(id(chain))  # kept: a fold, or a junction's arm up to a gap (a dashed junction), not a spur
    while True:
        degree = np.zeros(len(nodes), int)
        for chain in chains:
            for end in (chain.start, chain.end):
                if end != FREE:
                    degree[end] += 1
        spurs = [i for i, chain in enumerate(chains)
                 if chain.length_m < spur_m and ((chain.start == FREE) != (chain.end == FREE))
                 and id(chain) not in leaving
                 and degree[chain.start if chain.start != FREE else chain.end] >= 2]
        if not spurs:
            break
        # Drop the shortest spur first: two short spurs of one node leave the longer one as the continuation.
        shortest = min(spurs, key=lambda i: chains[i].length_m)
        chains = [chain for i, chain in enumerate(chains) if i != shortest]
    node_chains: list[list[tuple[int, bool]]] = [[] for _ in range(len(nodes))]
    for index, chain in enumerate(chains):
        if chain.start != FREE:
            node_chains[chain.start].append((index, True))
        if chain.end != FREE and (chain.end != chain.start or len(chain.points) > 2):
            node_chains[chain.end].append((index, False))
    return Graph(chains, nodes, node_chains, fold_cues=fold_cues)


STUB_WIDTH = (0.75, 1.3)  # a short chain with the paint this many half-widths wide to its end is a piece of stripe


def _is_stripe_stub(view: BirdsEye, points: np.ndarray, tip: np.ndarray, half_width: float,
                    params: PathParams) -> bool:
    """Whether a short chain ending freely (``points`` toward its free end, the paint ending at ``tip``) is an arm
    of a dashed junction cut short by a gap: the paint the line's width all along it to its end, and beyond the
    end, across a gap, other paint or the edge of the view. Not a spur (a square end's fork, a sharp corner's: the
    paint narrows to the corner it runs into) nor a fold (wider than the line: two legs side by side)."""
    if _length(points) < half_width:
        return False  # a square end's fork, no longer than the paint is wide: its direction says nothing
    radius = _radius_along(view, points)
    if not np.all((radius >= STUB_WIDTH[0] * half_width) & (radius <= STUB_WIDTH[1] * half_width)):
        return False
    heading = _end_heading(points, half_width)
    if _runs_out_of_view(view, tip, heading, params.gap_m):
        return True
    landing = _landing(view, tip, heading, params)
    return landing is not None and _piece_label(view, landing) not in (0, _piece_label(view, points[-1]))


# ---------------------------------------------------------------------------------------------------------------
# Gaps


GAP_HEADING_M = 0.1  # the direction a gap is looked across in: the chain's over its last this many metres


@dataclass(frozen=True)
class _GapJoin:
    """A gap to join: from the end of chain ``chain`` (its start if ``at_start``) to ``target``: ("node", node),
    ("end", chain, at_start) or ("point", chain, point index)."""

    chain: int
    at_start: bool
    target: tuple
    pieces: frozenset  # the labels of the two pieces of paint it joins
    length_m: float  # from the chain's end to the target


def _join_gaps(view: BirdsEye, graph: Graph, params: PathParams, reach_m: float, half_width: float) -> Graph:
    """The graph joined across the gaps in the paint (dashes; a stop bar painted over the line; a dashed junction,
    whose stem may stop short of the bar or meet it only at a dash's corner): from each end of a chain that ends in
    the paint, or through the node it ends at (not at a fold's vertex), the paint nearest ahead across a gap (where
    ``_bridge`` looks), if it is another piece of paint, is joined by a straight chain to the skeleton there (within
    ``reach_m``: a pruned spur and the paint beyond its end): to a node or to a chain's end nearby, else to a point
    of a chain, which becomes a node. So a junction that the dashes' gaps cut apart is one node again, with a way
    to each piece of paint around it."""
    chains = graph.chains
    if not chains or _pieces(view)[0] <= 2:
        return graph  # one piece of paint: no gap in it
    sources = []  # (chain, at_start, its points toward that end, where it ends: the chain's end or the node)
    for index, chain in enumerate(chains):
        if len(chain.points) < 3 or chain.length_m < max(2.0 * half_width, 3.0 * view.cell_m):
            continue  # a fragment (a square end's fork, a stripe cut by the border): its direction says nothing
        for at_start in (True, False):
            points = chain.points[::-1] if at_start else chain.points
            node = chain.start if at_start else chain.end
            sources.append((index, at_start, points, points[-1] if node == FREE else graph.nodes[node]))
    joined = _joined(view, graph, sources, params, reach_m, half_width, from_paint=True)
    # On through the nodes the joins reach, across the next gap: a dashed route that crosses a line in a gap of its
    # own (dash, gap, the line, gap, dash) goes through that line by a join, not by a chain of paint.
    onward = [(index, False, chain.points, joined.nodes[chain.end]) for index, chain in enumerate(joined.chains)
              if index in joined.gaps]
    return _joined(view, joined, onward, params, reach_m, half_width, from_paint=False) if onward else joined


def _joined(view: BirdsEye, graph: Graph, sources: list, params: PathParams, reach_m: float, half_width: float,
            from_paint: bool) -> Graph:
    """``graph`` with the joins across the gaps ahead of ``sources`` ((chain, at_start, its points toward that end,
    where it ends)); ``from_paint``: the sources are chains of paint (whose direction the view's border bends, and
    whose free end may be a fold's vertex), not joins."""
    if not sources:
        return graph
    back_alongs = [arc_lengths(points[::-1]) for _, _, points, _ in sources]  # for the heading and the stretches
    headings = np.array([_end_heading(points, half_width, along)
                         for (_, _, points, _), along in zip(sources, back_alongs)])
    tips = _paint_ends(view, np.array([end for *_, end in sources]), headings, params.spur_m)
    landings = _landings(view, tips, headings, params)
    landed = np.flatnonzero(~np.isnan(landings[:, 0]))
    if not len(landed):
        return graph
    # The piece a source leaves from: its chain's (a join's: the piece at its far end, where it goes on from).
    leaving = np.array([points[len(points) // 2] if from_paint else end for _, _, points, end in
                        (sources[i] for i in landed)])
    own = dict(zip(landed.tolist(), _piece_labels(view, leaving).tolist()))
    piece_at = dict(zip(landed.tolist(), _piece_labels(view, landings[landed]).tolist()))
    across = [i for i, label in piece_at.items() if label not in (0, own[i])]  # else the same piece: no gap there
    if not across:
        return graph
    chain_label, node_label = _skeleton_labels(view, graph)
    if from_paint:
        # Where the border cuts a stripe its skeleton bends: no direction to look in.
        backs = [_last_stretch(sources[i][2], GAP_HEADING_M, back_alongs[i]) for i in across]
        inside = view.seen_at(np.vstack(backs), margin_cells=BORDER_TRIM_CELLS) if backs else np.zeros(0, bool)
        bounds = np.cumsum([0] + [len(back) for back in backs])
        across = [i for i, a, b in zip(across, bounds[:-1], bounds[1:]) if inside[a:b].all()]
    # A fold's vertex (a free end; the trace goes round it, not across) has paint wider than the line within
    # FOLD_PROBE_M of it: the ends with none there are not folds (one look at all of them; _wedge for the others).
    stretches = [_last_stretch(sources[i][2], FOLD_PROBE_M[1], back_alongs[i]) for i in across]
    widest = np.maximum.reduceat(_radius_along(view, np.vstack(stretches)),
                                 np.cumsum([0] + [len(x) for x in stretches])[:-1]) if stretches else np.zeros(0)
    skeleton = _SkeletonPoints(graph, chain_label, node_label)
    joins: list[_GapJoin] = []
    for i, wide in zip(across, widest):
        index, at_start, points, end = sources[i]
        may_fold = from_paint and _wide_enough_for_a_fold(wide, half_width, tips[i], graph.fold_cues)
        join = _gap_join(view, graph, params, index, at_start, points, end, float(headings[i]), tips[i],
                         landings[i], piece_at[i], reach_m, half_width, skeleton, may_fold, own[i])
        if join is not None:
            joins.append(join)
    # Two pieces of paint are joined once (both ends of a gap reach across it): by the shortest join, and not again
    # where an earlier pass joined them.
    done = {frozenset((node_label[graph.chains[c].start], node_label[graph.chains[c].end])) for c in graph.gaps}
    shortest: dict[frozenset, _GapJoin] = {}
    for join in joins:
        if join.pieces not in done and (join.pieces not in shortest or join.length_m < shortest[join.pieces].length_m):
            shortest[join.pieces] = join
    joins = [join for join in joins if shortest.get(join.pieces) is join]
    return _with_joins(view, graph, joins, params.cluster_m) if joins else graph


@functools.lru_cache(maxsize=2)
def _closed_paint(view: BirdsEye) -> tuple[tuple[int, int, int, int], np.ndarray]:
    """(window, its (h, w) uint8 0/1 cells): the view's paint after the skeleton's one-cell closing (``skeleton``'s),
    on the paint's window with a margin of PIECES_MARGIN_CELLS (beyond it the closing leaves no paint); the view has
    paint."""
    window = view.paint_window(PIECES_MARGIN_CELLS)
    assert window is not None
    row0, row1, col0, col1 = window
    paint = view.paint[row0:row1, col0:col1].astype(np.uint8)
    return window, cv2.morphologyEx(paint, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))


@functools.lru_cache(maxsize=2)
def _pieces(view: BirdsEye) -> tuple[int, np.ndarray]:
    """(count, (R + 4, C + 4) int32 labels) of the pieces of paint the skeleton sees (after its one-cell closing,
    which joins pieces a cell apart; 0 = no paint; count includes it), on the grid padded by two bare cells (cell
    (r, c) at [r + 2, c + 2]: a cell off the grid by one has its neighbours in the array)."""
    rows, cols = view.paint.shape
    labels = np.zeros((rows + 2 * PIECES_PAD, cols + 2 * PIECES_PAD), np.int32)
    if view.paint_bounds is None:
        return 1, labels
    # On the paint's window (its even offsets keep the labels the whole grid's): beyond it there is no paint.
    (row0, row1, col0, col1), closed = _closed_paint(view)
    count, labels[row0 + PIECES_PAD:row1 + PIECES_PAD, col0 + PIECES_PAD:col1 + PIECES_PAD] = \
        cv2.connectedComponents(closed, connectivity=8)
    return count, labels


PIECES_MARGIN_CELLS = 2  # the closing's dilation reaches a cell beyond the paint, its erosion one more
PIECES_PAD = 2
# _piece_labels looks at a cell and its four edge neighbours, in this order, in the padded grid's flat index.
PIECE_STEPS = ((0, 0), (-1, 0), (1, 0), (0, -1), (0, 1))


def _skeleton_labels(view: BirdsEye, graph: Graph) -> tuple[list[int], list[int]]:
    """The piece of paint (``_pieces``' label) each chain and each node lies in (0 for a join: it lies across a
    gap; a node off the paint takes its chains')."""
    middles = [chain.points[len(chain.points) // 2] for chain in graph.chains]
    labels = _piece_labels(view, np.vstack(middles + [graph.nodes.reshape(-1, 2)])).tolist()
    chain_label = [0 if index in graph.gaps else label for index, label in enumerate(labels[:len(middles)])]
    node_label = [label or max([chain_label[c] for c, _ in at_node], default=0)
                  for label, at_node in zip(labels[len(middles):], graph.node_chains)]
    return chain_label, node_label


def _piece_label(view: BirdsEye, point: np.ndarray) -> int:
    """The label of the piece of paint at ``point`` (``_piece_labels`` of one point)."""
    return int(_piece_labels(view, point[None, :])[0])


def _piece_labels(view: BirdsEye, points: np.ndarray) -> np.ndarray:
    """(N,) the label of the piece of paint (``_pieces``) at each of the (N, 2) points, or at the first of its four
    neighbour cells that has one (a smoothed skeleton point may lie a cell off the paint); 0 for none."""
    labels = _pieces(view)[1]
    rows, cols = labels.shape
    cells = view.nearest_cells(points) + PIECES_PAD
    # A cell further off the grid than one has no neighbour on it: look at a bare padding cell instead.
    off = (cells[:, 0] < 1) | (cells[:, 0] > rows - 2) | (cells[:, 1] < 1) | (cells[:, 1] > cols - 2)
    cells[off] = 1
    around = labels.ravel()[(cells[:, 0] * cols + cells[:, 1])[:, None]
                            + np.array([dr * cols + dc for dr, dc in PIECE_STEPS])]
    return around[np.arange(len(around)), np.argmax(around != 0, axis=1)].astype(np.int64)


def _gap_join(view: BirdsEye, graph: Graph, params: PathParams, index: int, at_start: bool, points: np.ndarray,
              end: np.ndarray, heading: float, tip: np.ndarray, landing: np.ndarray, label: int, reach_m: float,
              half_width: float, skeleton: _SkeletonPoints, may_fold: bool, own: int) -> _GapJoin | None:
    """The join across the gap ahead of one end of chain ``index`` (``points`` toward that end, which is at ``end``,
    looking along ``heading`` from where the paint ends, ``tip``, onto another piece of paint, ``label``, at
    ``landing``, from the piece ``own``), or None (a fold: unless not ``may_fold``, no skeleton near where it
    lands)."""
    chain = graph.chains[index]
    node = chain.start if at_start else chain.end
    if node == FREE and may_fold and half_width > 0 \
            and _wedge(view, points, tip, half_width, graph.fold_cues) is not None:
        return None  # a sharp hairpin's vertex: the trace goes round it, not across
    best = skeleton.near(landing, reach_m, label, tip, heading, half_width)
    if best is None:
        return None
    if best[0] == "point":
        best = _near_end(graph, best[1], best[2], params.cluster_m, _spur_m(params, half_width), end,
                         skeleton.node_label, label)
    if best[0] == "node" and best[1] == node:
        return None
    target = graph.nodes[best[1]] if best[0] == "node" else graph.chains[best[1]].points[
        best[2] if best[0] == "point" else (0 if best[2] else -1)]
    return _GapJoin(index, at_start, best, frozenset((own, label)), vector_length(target - end))


def _last_stretch(points: np.ndarray, length_m: float, back_along: np.ndarray | None = None) -> np.ndarray:
    """The points of a polyline within ``length_m`` (along it) of its last point (``back_along``: the distances back
    along it from there, ``arc_lengths(points[::-1])``, if known)."""
    back = points[::-1]
    along = arc_lengths(back) if back_along is None else back_along
    return back[along <= length_m]


def _scrap(view: BirdsEye, graph: Graph, c: int, at_start: bool, half_width: float) -> bool:
    """Whether the way out of a node along chain ``c`` is a scrap, not a way: it ends freely in view within the
    line's width (a square end's fork left at a lone dash's node, which a join across a gap has made a junction)."""
    chain = graph.chains[c]
    if (chain.end if at_start else chain.start) != FREE or chain.length_m >= 2.0 * half_width:
        return False
    points = _oriented(chain, at_start)
    return not _runs_out_of_view(view, points[-1], _heading(points, True, 0.1), 0.05)


def _sides_across(view: BirdsEye, graph: Graph, c: int, k: int, incoming: float, params: PathParams,
                  half_width: float) -> list[tuple[np.ndarray, int, Branch]]:
    """The ways along chain ``c`` either side of its point ``k`` (a stripe across the way ``incoming`` (rad) came):
    (points from there on, the node or FREE at that end, the branch), without a side that ends freely within the
    line's width or the stripe's own (a stripe's overhang beyond a corner: not a way); none on a scrap of paint
    thinner than the line."""
    chain = graph.chains[c]
    radius = float(_radius_along(view, chain.points[k:k + 1])[0])
    if radius < STUB_WIDTH[0] * half_width:
        return []  # thinner than the line: a scrap of paint, not a stripe
    width = max(2.0 * half_width, 2.0 * radius)
    sides = []
    for points, end in ((chain.points[k:], chain.end), (chain.points[:k + 1][::-1], chain.start)):
        length = _length(points)
        if len(points) < 2 or (end == FREE and length < width):
            continue
        steps = norms(step_vectors(points))
        far = min(int(steps.cumsum().searchsorted(params.branch_probe_m)) + 1, len(points) - 1)
        direction = math.atan2(*(points[far] - points[0])[::-1])
        out_of_view = end == FREE and _runs_out_of_view(view, points[-1], _heading(points, True, 0.1), 0.05)
        sides.append((points, end, Branch(direction, _wrap(direction - incoming), length, out_of_view)))
    return sides


def _straight_on_unseen(view: BirdsEye, graph: Graph, node: int, point: BranchingPoint, params: PathParams) -> bool:
    """Whether at a dashed junction (a way out of ``node`` crosses a gap) with no way straight on, the line may yet
    go straight on across a gap the camera does not see: the floor there is not all in view. Then it is not
    decided yet (an X crossing of dashed lines whose dash beyond is still out of view looks like a T)."""
    if not any(c in graph.gaps for c, _ in graph.node_chains[node]):
        return False
    return _straight_on_unseen_at(view, point, params)


def _straight_on_unseen_at(view: BirdsEye, point: BranchingPoint, params: PathParams) -> bool:
    """``_straight_on_unseen`` at a branching point across a gap."""
    if any(abs(branch.angle_rad) <= math.radians(BRIDGE_FAN_DEG) for branch in point.branches):
        return False
    tip = _paint_end(view, point.position, point.incoming_rad, reach_m=params.spur_m)
    return _runs_out_of_view(view, tip, point.incoming_rad, params.gap_m)


def _skeleton_across(view: BirdsEye, graph: Graph, point: np.ndarray, direction: float, visited: set[int],
                     params: PathParams, half_width: float) -> tuple | None:
    """Across a gap ahead of ``point`` onto paint with no chain where it begins: the skeleton of that paint further in
    (``_SkeletonPoints.near``, as a join's target: a node with a way not yet taken, or a point of a chain not yet
    walked), or None."""
    landing = _landing(view, point, direction, params)
    if landing is None or half_width <= 0:
        return None
    label = _piece_label(view, landing)
    if label == 0:
        return None
    chain_label, node_label = _skeleton_labels(view, graph)
    chain_label = [0 if index in visited else value for index, value in enumerate(chain_label)]
    node_label = [value if any(c not in visited for c, _ in at_node) else 0
                  for value, at_node in zip(node_label, graph.node_chains)]
    best = _SkeletonPoints(graph, chain_label, node_label).near(landing, _stub_reach_m(params, half_width), label,
                                                                point, direction, half_width)
    if best is not None and best[0] == "point":
        best = _near_end(graph, best[1], best[2], params.cluster_m, _spur_m(params, half_width), point,
                         node_label, label)
        if best[0] == "end":
            best = ("point", best[1], 0 if best[2] else len(graph.chains[best[1]].points) - 1)
    return best


def _spur_m(params: PathParams, half_width: float) -> float:
    """The longest spur (build_graph's, for a line ``half_width`` wide)."""
    return max(params.spur_m, SPUR_WIDTHS * 2.0 * half_width)


def _stub_reach_m(params: PathParams, half_width: float) -> float:
    """How far in from where a piece of paint begins its skeleton may start: a spur pruned there and the paint
    beyond its end."""
    return _spur_m(params, half_width) + 2.0 * half_width


class _SkeletonPoints:
    """A graph's chain points and nodes in one array, with the piece of paint each lies in, to look up where a way
    across a gap meets the skeleton (``near``)."""

    def __init__(self, graph: Graph, chain_label: list[int], node_label: list[int]) -> None:
        self.chain_label, self.node_label = chain_label, node_label
        counts = [len(chain.points) for chain in graph.chains]
        self.points = np.vstack([chain.points for chain in graph.chains] + [graph.nodes.reshape(-1, 2)])
        # Per row: the chain and its point index (node rows: -1 and the node), and its piece of paint.
        self.chain = np.concatenate([np.repeat(np.arange(len(counts)), counts), np.full(len(graph.nodes), -1)])
        self.index = np.concatenate([np.arange(count) for count in counts] + [np.arange(len(graph.nodes))]) \
            if counts else np.arange(len(graph.nodes))
        self.label = np.concatenate([np.repeat(np.array(chain_label, int), counts), np.array(node_label, int)]) \
            if counts else np.array(node_label, int)

    def near(self, landing: np.ndarray, reach_m: float, label: int, origin: np.ndarray, direction: float,
             half_width: float) -> tuple | None:
        """Where a way from ``origin`` along ``direction`` (rad) across a gap, landing on the piece of paint
        ``label`` at ``landing``, meets that paint's skeleton (within ``reach_m`` of the landing): of the points about
        as near the landing as the nearest (within ``half_width`` more), the one nearest the way, and early along it
        (a way's direction is good to a few degrees: its offset from the way, to some WAY_SLANT of the distance along
        it, is noise); so a stem's way meets its bar where it crosses the bar's centreline, not at the bar's nearest
        corner, and a way that runs on along the paint meets it at its end. Else the point nearest the landing.
        ("node", node) or ("point", chain, point index); a node before a chain's point as near."""
        gaps = norms(self.points - landing)
        rows = np.flatnonzero((self.label == label) & (gaps <= reach_m))
        if not len(rows):
            return None
        unit = np.array([math.cos(direction), math.sin(direction)])
        offsets = self.points[rows] - origin
        along = offsets @ unit
        across = np.abs(offsets @ np.array([-unit[1], unit[0]]))
        gaps = gaps[rows]
        on_way = (across <= half_width) & (along >= 0.0) & (gaps <= gaps.min() + half_width)
        cost = np.where(on_way, across + WAY_SLANT * along, np.inf) if on_way.any() else gaps
        # Nodes first among equals: a node and a chain's point beside it are one place, and the node is the junction.
        row = rows[int(np.lexsort((self.chain[rows] >= 0, np.round(cost / 0.002)))[0])]
        return ("node", int(self.index[row])) if self.chain[row] < 0 else ("point", int(self.chain[row]),
                                                                             int(self.index[row]))


WAY_SLANT = 0.3  # _SkeletonPoints.near: offsets from a way across a gap up to this slope (17 degrees) may be its error


def _near_end(graph: Graph, index: int, k: int, within_m: float, free_within_m: float, source: np.ndarray,
              node_label: list[int], label: int) -> tuple:
    """Point ``k`` of chain ``index`` as the target of a join from ``source``: a node of the same paint (``label``)
    within ``within_m`` of it (a junction's node, a few centimetres from where its chains begin), else the chain's
    end when that is within ``within_m`` along it (``free_within_m`` for a free end nearer the source: what the
    join would leave behind it is a dash's end bent by the skeleton, not a way), else the point itself."""
    chain = graph.chains[index]
    point = chain.points[k]
    near = [(vector_length(position - point), node) for node, position in enumerate(graph.nodes)
            if node_label[node] == label and graph.node_chains[node]]
    if near and min(near)[0] <= within_m:
        return ("node", min(near)[1])
    along = arc_lengths(chain.points)
    to_source = vector_length(point - source)
    for at_start, left in sorted(((True, along[k]), (False, along[-1] - along[k])), key=lambda side: side[1]):
        end = chain.start if at_start else chain.end
        behind = end == FREE and vector_length(chain.points[0 if at_start else -1] - source) < to_source
        if left <= (free_within_m if behind else within_m) or k in (0, len(chain.points) - 1):
            if end != FREE and len(graph.node_chains[end]) != 1:
                return ("node", end)
            return ("end", index, at_start)
    return ("point", index, k)


def _with_joins(view: BirdsEye, graph: Graph, joins: list[_GapJoin], within_m: float) -> Graph:
    """The graph with the joins' chains in it: a chain end a join starts or ends at becomes a node (unless it is
    one), a chain a join ends on is split at that point into two chains meeting at a new node (one node for the
    joins that end within ``within_m`` of each other along it)."""
    nodes = [position for position in graph.nodes]
    end_nodes: dict[tuple[int, bool], int] = {}

    def end_node(index: int, at_start: bool) -> int:
        chain = graph.chains[index]
        node = chain.start if at_start else chain.end
        if node != FREE:
            return node
        if (index, at_start) not in end_nodes:
            end_nodes[(index, at_start)] = len(nodes)
            nodes.append(chain.points[0 if at_start else -1].copy())
        return end_nodes[(index, at_start)]

    splits: dict[int, dict[int, int]] = {}  # chain -> point index -> node

    def target_node(target: tuple) -> int:
        if target[0] == "node":
            return target[1]
        if target[0] == "end":
            return end_node(target[1], target[2])
        _, index, k = target
        at_chain = splits.setdefault(index, {})
        points = graph.chains[index].points
        along = arc_lengths(points)
        for other, node in at_chain.items():
            if abs(along[other] - along[k]) <= within_m:
                return node  # two joins onto one junction (a crossing's arms from both sides): one node
        at_chain[k] = len(nodes)
        nodes.append(points[k].copy())
        return at_chain[k]

    # Nodes a chain already joins (a join of an earlier pass, a chain of paint) are not joined again.
    joined = {frozenset((chain.start, chain.end)) for chain in graph.chains if FREE not in (chain.start, chain.end)}
    bridges = []
    for join in joins:
        start, end = end_node(join.chain, join.at_start), target_node(join.target)
        if start == end or frozenset((start, end)) in joined:
            continue  # both ends of a gap reach across it: one join
        joined.add(frozenset((start, end)))
        bridges.append((start, end))
    chains, gaps = [], set()
    for index, chain in enumerate(graph.chains):
        start = end_nodes.get((index, True), chain.start)
        end = end_nodes.get((index, False), chain.end)
        cuts = sorted(splits.get(index, {}).items())
        bounds = [(0, start)] + cuts + [(len(chain.points) - 1, end)]
        for (a, node_a), (b, node_b) in zip(bounds[:-1], bounds[1:]):
            if b > a:
                if index in graph.gaps:
                    gaps.add(len(chains))  # a piece of a join is a join
                chains.append(Chain(chain.points[a:b + 1], node_a, node_b))
    gaps |= set(range(len(chains), len(chains) + len(bridges)))
    for start, end in bridges:
        chains.append(Chain(_straight(nodes[start], nodes[end], view.cell_m), start, end))
    node_chains: list[list[tuple[int, bool]]] = [[] for _ in nodes]
    for index, chain in enumerate(chains):
        if chain.start != FREE:
            node_chains[chain.start].append((index, True))
        if chain.end != FREE and (chain.end != chain.start or len(chain.points) > 2):
            node_chains[chain.end].append((index, False))
    return Graph(chains, np.array(nodes).reshape(-1, 2), node_chains, gaps=frozenset(gaps),
                 fold_cues=graph.fold_cues)


def _straight(a: np.ndarray, b: np.ndarray, step_m: float) -> np.ndarray:
    """(N, 2): the segment from ``a`` to ``b`` with a point about every ``step_m`` (both ends, N >= 2)."""
    count = max(1, int(math.ceil(vector_length(b - a) / step_m)))
    return a + (np.arange(count + 1) / count)[:, None] * (b - a)


# ---------------------------------------------------------------------------------------------------------------
# Tracing


def _heading(points: np.ndarray, at_end: bool, reach_m: float) -> float:
    """Direction of travel (rad) along a polyline, measured over about ``reach_m``: arriving at its last point
    (``at_end``), or leaving its first."""
    pts = points[::-1] if at_end else points
    along = arc_lengths(pts)
    k = min(max(int(along.searchsorted(reach_m)), 1), len(pts) - 1)
    delta = pts[0] - pts[k] if at_end else pts[k] - pts[0]
    return math.atan2(delta[1], delta[0])


def _arrival_heading(tail: np.ndarray, otherwise: float) -> float:
    """``_heading(tail, at_end=True, reach_m=0.15)`` when the polyline is longer than 3 cm, else ``otherwise``: the
    trace's way in, its steps' lengths taken once for both."""
    if len(tail) < 2:
        return otherwise
    lengths = norms(step_vectors(tail))
    if not float(lengths.sum()) > 0.03:  # _length(tail)
        return otherwise
    along = np.empty(len(tail))
    along[0] = 0.0
    np.cumsum(lengths[::-1], out=along[1:])  # arc_lengths(tail[::-1])
    k = min(max(int(along.searchsorted(0.15)), 1), len(tail) - 1)
    delta = tail[-1] - tail[-1 - k]
    return math.atan2(delta[1], delta[0])


def _end_heading(points: np.ndarray, half_width: float, back_along: np.ndarray | None = None) -> float:
    """Direction (rad) a polyline arrives at its last point in, over GAP_HEADING_M before its last ``half_width``
    (where a skeleton bends into a square end's corner), or as much of that as it has (``back_along``: as for
    ``_last_stretch``)."""
    back = points[::-1]
    along = arc_lengths(back) if back_along is None else back_along
    near = min(int(along.searchsorted(half_width)), len(back) - 2) if along[-1] > half_width + 0.03 else 0
    far = max(min(int(along.searchsorted(along[near] + GAP_HEADING_M)), len(back) - 1), near + 1)
    delta = back[near] - back[far]
    return math.atan2(delta[1], delta[0])


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def _oriented(chain: Chain, from_start: bool) -> np.ndarray:
    return chain.points if from_start else chain.points[::-1]


@functools.lru_cache(maxsize=16)
def _steps_ahead(step_m: float, reach_m: float) -> np.ndarray:
    """(M,) distances ahead every ``step_m`` up to ``reach_m`` (the probes of ``_paint_end``); read-only."""
    distances = np.arange(step_m, reach_m + step_m / 2, step_m)
    distances.flags.writeable = False
    return distances


def _paint_end(view: BirdsEye, point: np.ndarray, direction: float, reach_m: float) -> np.ndarray:
    """Where the paint ends going from ``point`` along ``direction`` (at most ``reach_m`` on)."""
    unit = np.array([math.cos(direction), math.sin(direction)])
    distances = _steps_ahead(view.cell_m, reach_m)
    cells = view.nearest_cells(point + distances[:, None] * unit)
    painted = _painted(view, cells)
    # The first probe off the paint (or out of the grid) ends it: the paint reaches the probe before that one.
    reach = int(painted.argmin()) if not painted.all() else len(painted)
    return point if reach == 0 else point + distances[reach - 1] * unit


def _painted(view: BirdsEye, cells: np.ndarray) -> np.ndarray:
    """(N,) bool: the (N, 2) int cells are inside the grid and painted."""
    painted, inside = _at_cells(view.paint, cells)
    painted &= inside
    return painted


def _at_cells(grid: np.ndarray, cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """((N,) the values of the 2D ``grid`` at the (N, 2) int64 cells (row, col), any value for a cell off it; (N,)
    bool: the cell is on it)."""
    rows, cols = grid.shape
    r, c = cells[:, 0], cells[:, 1]
    # A negative index read as unsigned is larger than any: one comparison a side.
    inside = (r.view(np.uint64) < rows) & (c.view(np.uint64) < cols)
    return grid.ravel()[np.where(inside, r * cols + c, 0)], inside


def _runs_out_of_view(view: BirdsEye, point: np.ndarray, direction: float, reach_m: float) -> bool:
    """Whether the floor ahead of ``point`` (a fan of +-20 degrees, ``reach_m`` long) leaves the camera's view."""
    distances = _fan_steps(view.cell_m, reach_m)
    units = np.array([[math.cos(direction + offset), math.sin(direction + offset)] for offset in (-0.35, 0.0, 0.35)])
    probes = point + distances[None, :, None] * units[:, None, :]
    return not bool(view.seen_at(probes.reshape(-1, 2), margin_cells=2).all())


@functools.lru_cache(maxsize=16)
def _fan_steps(cell_m: float, reach_m: float) -> np.ndarray:
    """(M,) the distances ahead ``_runs_out_of_view`` probes at (about every other cell); read-only."""
    distances = np.linspace(cell_m, reach_m, max(2, int(reach_m / cell_m / 2)))
    distances.flags.writeable = False
    return distances


MISALIGNED_COST_M = 0.2  # choosing where to start: a chain across the start direction counts as this much further


def nearest_on_chains(graph: Graph, point: np.ndarray, direction: float | None = None) -> tuple[int, int, float] | None:
    """(chain index, point index, distance m) of the chain point nearest ``point``, or None without chains. With a
    ``direction`` (rad), chains running across it count as up to MISALIGNED_COST_M further (beside a junction the
    side branch may be as near as the way on)."""
    best, best_cost = None, math.inf
    unit = None if direction is None else np.array([math.cos(direction), math.sin(direction)])
    for index, chain in enumerate(graph.chains):
        distances = norms(chain.points - point)
        cost = distances
        if unit is not None and len(chain.points) >= 2:
            tangents, lengths = chain.tangents
            cost = distances + MISALIGNED_COST_M * (1.0 - np.abs(tangents @ unit) / lengths)
        k = int(cost.argmin())
        if cost[k] < best_cost:
            best, best_cost = (index, k, float(distances[k])), float(cost[k])
    return best


def _enter(graph: Graph, index: int, k: int, direction: float) -> tuple[np.ndarray, int, float]:
    """Enter chain ``index`` at its point ``k`` going as near ``direction`` as it allows: (points from there on, the
    node or FREE at that end, how well the way matches: cosine of the angle)."""
    chain = graph.chains[index]
    unit = np.array([math.cos(direction), math.sin(direction)])
    options = []
    for points, end in ((chain.points[k:], chain.end), (chain.points[:k + 1][::-1], chain.start)):
        if len(points) < 2:
            # Entered at the chain's last point: a way on only through the node there (the chain under the vehicle
            # may end right ahead of it, where a hairpin's legs meet), judged by the direction to that node.
            delta = graph.nodes[end] - points[0] if end != FREE else np.zeros(2)
            match = float(delta @ unit / vector_length(delta)) if vector_length(delta) > 1e-3 else -2.0
            options.append((points, end, match))
            continue
        steps = norms(step_vectors(points))
        j = min(int(steps.cumsum().searchsorted(0.1)) + 1, len(points) - 1)
        delta = points[j] - points[0]
        options.append((points, end, float(delta @ unit / max(vector_length(delta), 1e-9))))
    return max(options, key=lambda option: option[2])


def trace(view: BirdsEye, graph: Graph, start: np.ndarray, start_direction: float, params: PathParams,
          choose: Choose, line_width_m: float | None = None, hint: np.ndarray | None = None) -> Trace | None:
    """The path from the skeleton point nearest ``start`` (floor m), walked along ``start_direction`` (rad), or None
    when no skeleton point is within ``start_radius_m``. ``line_width_m``: the line's width where known better than
    from this frame alone (a frame that sees only a fold sees no single stripe); ``hint``: the remembered path on
    from the start (floor m), which tells the legs of a fold apart where the paint alone cannot."""
    found = nearest_on_chains(graph, np.asarray(start, dtype=float), start_direction)
    if found is None or found[2] > params.start_radius_m:
        return None
    index, k, _ = found
    start_point = graph.chains[index].points[k]
    near_node = False
    for position, chains in zip(graph.nodes, graph.node_chains):
        if vector_length(position - start_point) >= params.cluster_m + 0.04:
            continue
        if len(chains) >= 3:
            # Right at a branching point every branch is as near: no start here (the caller starts further on,
            # with what it remembers of the way through).
            return None
        near_node = near_node or bool(chains)
    points, exit_end, match = _enter(graph, index, k, start_direction)
    if len(points) >= 2:
        # Begin where the start projects on the way taken, not at a skeleton point behind it.
        cut = _cut_before(points, np.asarray(start, dtype=float))
        points = cut if len(cut) >= 2 else points
    visited = {index}
    if match < 0.5:
        # The chain here does not go our way (the end of a dash that leads back, a stub cut by the view's edge):
        # what is ahead lies across a gap.
        points, exit_end = graph.chains[index].points[k:k + 1], FREE
    pieces = [points]
    branching: list[tuple[BranchingPoint, int | None]] = []
    total = _length(pieces[0])
    end_kind = "open"
    half_width = 0.5 * (line_width_m if line_width_m else graph.line_width_m)
    # The chain being walked: its index, where its points begin in ``pieces``, the node it was entered from.
    chain_now, chain_piece, entry_node = index, 0, (FREE if match < 0.5 else _other_end(graph, index, exit_end))
    # After a fold, or starting on one on the way back from its vertex: (tip, normal, side of the way back).
    fold_line = _leaving_fold(view, graph, index, exit_end, np.asarray(start, dtype=float), half_width, params) \
        if match >= 0.5 and half_width > 0 else None
    while total < params.max_length_m:
        tail = np.concatenate(pieces)
        incoming = _arrival_heading(tail, start_direction)
        if exit_end != FREE:
            ways = [(c, at_start) for c, at_start in graph.node_chains[exit_end]
                    if c not in visited and not _scrap(view, graph, c, at_start, half_width)]
            chosen = None
            if fold_line is not None and len(ways) >= 2:
                # Back from a fold (or from the start, on a fold's way back) to where its legs part: the way back is
                # the leg the remembered path runs on, else the one on its side, never the one the vehicle came
                # along; if neither tells, the trace stops here (and the memory goes on).
                chosen = _way_along(graph, ways, hint) if hint is not None else None
                chosen = chosen or _way_on_side(graph, exit_end, ways, fold_line)
                if chosen is None:
                    break
            elif len(ways) == 2 and half_width > 0:
                # One way a fold (a sharp hairpin's vertex: both legs in one stripe), the other the leg back: along
                # the fold and back, not a branching point.
                folds = [w for w in ways if _is_fold_stub(view, graph, w, half_width, params)]
                if len(folds) == 1:
                    chosen = folds[0]
            if chosen is None and len(ways) == 1:
                chosen = ways[0]
            elif chosen is None and len(ways) >= 2:
                branches = tuple(_branch(view, graph, c, at_start, incoming, params) for c, at_start in ways)
                point = BranchingPoint(graph.nodes[exit_end].copy(), incoming,
                                       _with_straight_offs(tail, graph, ways, branches))
                pick = None if _straight_on_unseen(view, graph, exit_end, point, params) else choose(point)
                branching.append((point, pick))
                if pick is None:
                    pieces.append(graph.nodes[exit_end][None, :])
                    end_kind = "junction"
                    break
                chosen = ways[pick]
            after_fold, fold_line = fold_line is not None, None
            if chosen is not None:
                c, at_start = chosen
                visited.add(c)
                if not after_fold:  # back from a fold the way back's leg ends beside the node, off the stripe's middle
                    pieces.append(graph.nodes[exit_end][None, :])
                chain_now, chain_piece, entry_node = c, len(pieces), exit_end
                pieces.append(_oriented(graph.chains[c], at_start))
                exit_end = graph.chains[c].end if at_start else graph.chains[c].start
                total += _length(pieces[-1])
                continue
        # A free end (or a node with no way on): on to where the paint ends, then across a gap if one is there.
        end_point = tail[-1]
        painted_end = _paint_end(view, end_point, incoming, reach_m=params.spur_m)
        if chain_now is not None and half_width > 0:
            # A fold: the line's two legs side by side, meeting where the paint ends (a sharp hairpin). The way on
            # is the other leg, back past the start of the stripe.
            before = np.concatenate(pieces[:chain_piece]) if chain_piece > 0 else None
            fold = _fold(view, graph, chain_now, np.concatenate(pieces[chain_piece:]), painted_end, half_width, before,
                         start_direction, hint)
            if fold is not None and not _cut_by_border(view, painted_end, 2.0 * half_width):
                loop, tip, normal, back_side = fold
                # The node where the stripe began sits between the legs: the legs replace it.
                pieces = pieces[:chain_piece - 1 if chain_piece > 0 and entry_node != FREE else chain_piece] + [loop]
                total = _length(np.concatenate(pieces))
                chain_now = None
                if entry_node != FREE:
                    exit_end, fold_line = entry_node, (tip, normal, back_side)
                    continue
                back = _heading(loop, at_end=True, reach_m=0.1)
                end_kind = "open" if _runs_out_of_view(view, loop[-1], back, params.gap_m) else "end"
                break
        if vector_length(painted_end - end_point) > 1e-6:
            pieces.append(painted_end[None, :])
        jump = _bridge(view, graph, painted_end, incoming, visited, params)
        if jump is None:
            end_kind = "open" if _runs_out_of_view(view, painted_end, incoming, params.gap_m) else "end"
            break
        c, k, landing = jump
        inner = _skeleton_across(view, graph, painted_end, incoming, visited, params, half_width) \
            if c is None else None
        if inner is not None and inner[0] == "node":
            # The paint across the gap is a junction's, its stub this side pruned as a spur (a dashed T's stem
            # meeting the bar in a dash of its own): on to the junction, not back across the gap by a join there.
            node = inner[1]
            if node == exit_end:  # the junction the trace is at, with no way on left: going "on" to it never ends
                end_kind = "open" if _runs_out_of_view(view, painted_end, incoming, params.gap_m) else "end"
                break
            pieces.append(graph.nodes[node][None, :])
            total += vector_length(graph.nodes[node] - painted_end)
            back = np.array([-math.cos(incoming), -math.sin(incoming)])
            for way, at_start in graph.node_chains[node]:
                way_points = _oriented(graph.chains[way], at_start)
                if way in graph.gaps and (way_points[-1] - way_points[0]) @ back > BACK_COS * _length(way_points):
                    visited.add(way)
            exit_end, chain_now = node, None
            continue
        if inner is not None:
            c, k = inner[1], inner[2]
        if c is None:
            # A blob with no skeleton chain of its own (a short dash): through its middle to its far side.
            pieces.append(landing)
            exit_end = FREE
            chain_now = None
            total += _length(np.concatenate([painted_end[None, :], landing]))
            continue
        visited.add(c)
        points, exit_end, entry_match = _enter(graph, c, k, incoming)
        if entry_match < 0.5:
            # Across the gap a stripe runs across the way (a dashed corner, a dashed T whose stem stops short of its
            # bar): its sides that go on are the ways; with two, a branching point there.
            # (As wide as the line came along, at least: a frame at the route's end may see scraps only, and the
            # line's width taken over the last frames shrinks with them.)
            came = median(_radius_along(view, graph.chains[chain_now].points)) if chain_now is not None \
                else 0.0
            sides = _sides_across(view, graph, c, k, incoming, params, max(half_width, came))
            if len(sides) >= 2:
                point = BranchingPoint(graph.chains[c].points[k].copy(), incoming,
                                       tuple(branch for _, _, branch in sides))
                pick = None if _straight_on_unseen_at(view, point, params) else choose(point)
                branching.append((point, pick))
                if pick is None:
                    pieces.append(graph.chains[c].points[k][None, :])
                    end_kind = "junction"
                    break
                points, exit_end = sides[pick][:2]
            elif sides:
                points, exit_end = sides[0][:2]
        chain_now, chain_piece, entry_node = c, len(pieces), FREE
        pieces.append(points)
        total += _length(points) + vector_length(points[0] - painted_end)
    points = unfold(_dedupe(np.concatenate(pieces)))
    if end_kind == "open":
        points = _trim_at_border(view, points)
    if near_node and hint is not None and not _runs_along(points, hint):
        # Beside a node the nearest chain may be the wrong way out of it (where a sharp hairpin's legs come apart,
        # at a dashed junction whose way on lies across a gap): a trace that leaves the remembered path there is no
        # start either.
        return None
    # Entered across and ended at the first paint end: the start point and where the paint ends across.
    crossed = match < 0.5 and end_kind == "end" and len(pieces) <= 2
    return Trace(points, end_kind, branching, crossed)


def _cut_by_border(view: BirdsEye, tip: np.ndarray, width_m: float) -> bool:
    """Whether the paint ending at ``tip`` ends there because the view's border cuts a stripe (``width_m`` wide):
    within 1.5 widths of the tip the paint meets the border along a line's width or more (a stripe the border
    cuts at a slant narrows to the cut's acute corner like a fold's wedge; a fold's rounded tip only touches it)."""
    if view.seen_at(tip[None, :], margin_cells=2)[0]:
        return False
    reach = int(math.ceil(1.5 * width_m / view.cell_m))
    r, c = view.nearest_cells(tip[None, :])[0]
    rows, cols = view.seen.shape
    # The box around the tip with a cell more on each side, so that its seen cells next to an unseen one (or to the
    # grid's edge) are the view's border there.
    r0, r1, c0, c1 = r - reach - 1, r + reach + 2, c - reach - 1, c + reach + 2
    seen = np.zeros((r1 - r0, c1 - c0), np.uint8)
    paint = np.zeros_like(seen, dtype=bool)
    rr0, rr1, cc0, cc1 = max(r0, 0), min(r1, rows), max(c0, 0), min(c1, cols)
    seen[rr0 - r0:rr1 - r0, cc0 - c0:cc1 - c0] = view.seen[rr0:rr1, cc0:cc1]
    paint[rr0 - r0:rr1 - r0, cc0 - c0:cc1 - c0] = view.paint[rr0:rr1, cc0:cc1]
    inner = cv2.erode(seen, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=0)
    cut = np.argwhere((paint & (inner == 0))[1:-1, 1:-1])
    if len(cut) < 2:
        return False
    # The cut's length: the diagonal of the box its cells span (they lie along the border).
    return float(np.linalg.norm(cut.max(axis=0) - cut.min(axis=0))) * view.cell_m >= width_m


BACK_COS = 0.7  # a way within 45 degrees of straight back

HINT_CHECK_M = 0.25  # a trace starting beside a node runs along the remembered path for its first this many metres
HINT_GAP_M = 0.06  # ... within this of it


def _runs_along(points: np.ndarray, hint: np.ndarray) -> bool:
    """Whether the polyline ``points`` stays within HINT_GAP_M of the polyline ``hint`` over its first HINT_CHECK_M
    (as far as the hint goes: a hint shorter than 5 cm says nothing), or leaves it only to go round the fold where
    the hint turns back (``_round_the_fold``)."""
    hint_length = _length(hint)
    if len(hint) < 2 or hint_length < 0.05:
        return True
    along = arc_lengths(points)
    probe = points[along <= min(HINT_CHECK_M, hint_length)]
    return bool(np.all(_gaps_to(probe, hint) <= HINT_GAP_M)) or _round_the_fold(points, hint)


def _gaps_to(points: np.ndarray, polyline: np.ndarray) -> np.ndarray:
    """(N,) each of ``points``' distance to the polyline ``polyline`` (at least 2 points)."""
    start, vec = polyline[:-1], step_vectors(polyline)
    lengths2 = np.maximum(row_dots(vec, vec), 1e-12)
    t = np.clip(((points[:, None, :] - start[None, :, :]) * vec[None, :, :]).sum(axis=2) / lengths2, 0.0, 1.0)
    return np.linalg.norm(start[None, :, :] + t[:, :, None] * vec[None, :, :] - points[:, None, :], axis=2).min(axis=1)


HINT_FOLD_COS = -0.5  # a path turning back by over 120 degrees: a fold's vertex
HINT_FOLD_ARM_M = 0.1  # ... its way in and out judged over this much of it either side
HINT_FOLD_ROUND_M = 0.05  # ... either side of a rounded turn this long (the remembered path rounds the vertex)
HINT_FOLD_REACH_M = 0.15  # a trace going round that fold leaves the remembered path only this near its vertex
HINT_REJOIN_M = 0.1  # ... and runs along its way back out for this long


def _fold_at(points: np.ndarray, within_m: float) -> float | None:
    """Where along ``points`` (m) the polyline first turns back by more than HINT_FOLD_COS allows (its headings
    over HINT_FOLD_ARM_M before that point and after HINT_FOLD_ROUND_M more), looked for over its first
    ``within_m``; None if it does not."""
    along = arc_lengths(points)
    if along[-1] < HINT_FOLD_ROUND_M + 1.5 * HINT_FOLD_ARM_M:
        return None

    # From half an arm in: the hint begins under the vehicle, which may be at the vertex already.
    last = min(within_m, along[-1] - HINT_FOLD_ROUND_M - HINT_FOLD_ARM_M)
    for s in np.arange(0.5 * HINT_FOLD_ARM_M, last + 1e-9, 0.01):
        out = s + HINT_FOLD_ROUND_M
        inward = point_along(points, along, s) - point_along(points, along, s - HINT_FOLD_ARM_M)
        outward = point_along(points, along, out + HINT_FOLD_ARM_M) - point_along(points, along, out)
        scale = vector_length(inward) * vector_length(outward)
        if scale > 1e-12 and float(inward @ outward) / scale < HINT_FOLD_COS:
            return float(s + 0.5 * HINT_FOLD_ROUND_M)
    return None


def fold_vertices(points: np.ndarray) -> np.ndarray:
    """(K, 2) every point of the polyline ``points`` (N, 2) where it turns back by more than HINT_FOLD_COS allows:
    its heading over HINT_FOLD_ARM_M before the point against its heading over HINT_FOLD_ARM_M after it (both at
    least half that long: not at the polyline's ends). ``_fold_at``'s test, at every point and without the rounded
    turn between the arms."""
    if len(points) < 3:
        return np.zeros((0, 2))
    along = arc_lengths(points)
    before = np.column_stack([np.interp(along - HINT_FOLD_ARM_M, along, points[:, i]) for i in (0, 1)])
    after = np.column_stack([np.interp(along + HINT_FOLD_ARM_M, along, points[:, i]) for i in (0, 1)])
    inward, outward = points - before, after - points
    inward_m, outward_m = norms(inward), norms(outward)
    long_enough = (inward_m >= 0.5 * HINT_FOLD_ARM_M) & (outward_m >= 0.5 * HINT_FOLD_ARM_M)
    cosine = row_dots(inward, outward) / np.maximum(inward_m * outward_m, 1e-12)
    return points[long_enough & (cosine <= HINT_FOLD_COS)]


def _round_the_fold(points: np.ndarray, hint: np.ndarray) -> bool:
    """Whether the polyline ``points`` goes round the fold the polyline ``hint`` turns back at: both turn back, the
    trace's excursion off the hint stays near the hint's vertex, and past its own turn the trace runs along the
    hint's way out. (Over a sharp hairpin's vertex the remembered path may turn back at the node where the legs
    part, 10 cm short of the paint's tip: a trace that follows the paint to the tip and back leaves that path by
    more than HINT_GAP_M and still runs along it.)"""
    hint_turn = _fold_at(hint, HINT_CHECK_M + HINT_FOLD_ARM_M)
    if hint_turn is None:
        return False
    own_turn = _fold_at(points, HINT_CHECK_M + HINT_FOLD_REACH_M)
    if own_turn is None:
        return False
    hint_along, along = arc_lengths(hint), arc_lengths(points)
    vertex = point_along(hint, hint_along, hint_turn)
    # The way out: from past the rounded turn (a trace back near the vertex itself may be on the way in).
    leave = hint_turn + 0.5 * HINT_FOLD_ROUND_M
    way_out = np.concatenate([point_along(hint, hint_along, leave)[None, :], hint[hint_along > leave]])
    if len(way_out) < 2:
        return False
    gaps = _gaps_to(points, hint)
    out = np.flatnonzero((along > own_turn) & (_gaps_to(points, way_out) <= HINT_GAP_M))
    if len(out) == 0:
        return False
    rejoin = out[0]
    # Off the hint only round the vertex, and back on its way out, running along it.
    if np.any((gaps[:rejoin] > HINT_GAP_M) & (norms(points[:rejoin] - vertex) > HINT_FOLD_REACH_M)):
        return False
    rest = points[rejoin:][along[rejoin:] - along[rejoin] <= HINT_REJOIN_M]
    if np.any(_gaps_to(rest, way_out) > HINT_GAP_M):
        return False
    # On along the way out, not across it (a trace ending just past its rejoin, where the memory takes it on, has
    # no direction to check there).
    progress = _arc_position(rest[-1], way_out) - _arc_position(rest[0], way_out)
    return _length(rest) < 0.01 or progress >= 0.5 * _length(rest)


def _arc_position(point: np.ndarray, polyline: np.ndarray) -> float:
    """How far along ``polyline`` (m) its point nearest ``point`` lies."""
    start, vec = polyline[:-1], step_vectors(polyline)
    lengths2 = np.maximum(row_dots(vec, vec), 1e-12)
    t = np.clip(((point[None, :] - start) * vec).sum(axis=1) / lengths2, 0.0, 1.0)
    k = int(np.argmin(norms(start + t[:, None] * vec - point[None, :])))
    return float(arc_lengths(polyline)[k] + t[k] * math.sqrt(lengths2[k]))


FOLD_PROBE_M = (0.05, 0.6)  # a fold is judged by the paint's width this far back from where it ends
FOLD_EXCESS = 0.35  # ... wider than the line by this many half-widths (and by FOLD_EXCESS_MIN_M) somewhere there
FOLD_EXCESS_MIN_M = 0.015
FOLD_PLATEAU_SHARE = 0.75  # paint within this share of its widest excess ...
FOLD_PLATEAU_M = 0.15  # ... over this much of the probe is one stripe, not a wedge, ...
FOLD_SIDE_BY_SIDE = 0.7  # ... unless its excess is this many half-widths (two legs side by side)


# At the vertex of a fold the remembered path went round (within KNOWN_FOLD_M of it) a fold is kept at less excess:
# a thin line's sharp vertex right under the vehicle widens the paint by 1.3-1.7 cm (5 cm line, 157 degrees), within
# a cell of what an ordinary stripe reads (the distance's levels on 1 cm cells), and the fold, found from further
# back where its wedge shows whole, was lost over its vertex (hairpin-201). A fold is found at the higher floor.
KNOWN_FOLD_M = 0.15
FOLD_EXCESS_KNOWN_MIN_M = 0.01


def _fold_excess_m(half_width: float, tip: np.ndarray, vertices: np.ndarray) -> float:
    """How much wider (m) than a line ``half_width`` wide the paint near the end ``tip`` must be for a fold there,
    given the fold ``vertices`` the remembered path knows."""
    known = len(vertices) > 0 and float(norms(vertices - tip[None, :]).min()) <= KNOWN_FOLD_M
    return max(FOLD_EXCESS * half_width, FOLD_EXCESS_KNOWN_MIN_M if known else FOLD_EXCESS_MIN_M)


def _wide_enough_for_a_fold(radius: float, half_width: float, tip: np.ndarray, cues: FoldCues) -> bool:
    """Whether paint of half-width ``radius`` near the end ``tip`` is wide enough for a fold's wedge, against the
    fold cues' half-width (else ``half_width``)."""
    reference = cues.reference_m(half_width)
    return radius - reference >= _fold_excess_m(reference, tip, cues.vertices)


def _other_end(graph: Graph, index: int, end: int) -> int:
    chain = graph.chains[index]
    return chain.start if end == chain.end else chain.end


def _radius_along(view: BirdsEye, points: np.ndarray) -> np.ndarray:
    """(N,) the paint's half-width (m) at each point: its distance to the paint's edge, the largest in a 3 x 3 cell
    neighbourhood (a smoothed skeleton point may sit a cell off the ridge); 0 for a point off the grid by more than a
    cell."""
    largest, inside = _at_cells(view.paint_distance_max3_m, view.nearest_cells(points) + 1)
    result = largest.astype(float)
    result[~inside] = 0.0
    return result


def _wedge(view: BirdsEye, points: np.ndarray, tip: np.ndarray, half_width: float,
           cues: FoldCues) -> np.ndarray | None:
    """(N,) how far each of ``points`` (a polyline ending at the paint's end ``tip``) lies between two legs of the
    line (half their centrelines' separation, m, for a line ``half_width`` wide), when the paint there is a wedge
    narrowing to the tip: two legs side by side meeting at a sharp hairpin's vertex; None when it is a single stripe
    (an end, a gap). Its width is judged against the fold ``cues``' half-width (else ``half_width``)."""
    # Each point's distance along the polyline to the tip: the steps from it on, summed from the tip back.
    to_tip = norms(step_vectors(np.concatenate([points, tip[None, :]])))[::-1].cumsum()[::-1]
    probe = (to_tip >= FOLD_PROBE_M[0]) & (to_tip <= FOLD_PROBE_M[1])
    if not probe.any():
        return None
    radius = _radius_along(view, points)
    if not _wide_enough_for_a_fold(float(radius[probe].max()), half_width, tip, cues):
        return None
    reference = cues.reference_m(half_width)
    excess = radius - reference
    widest = float(excess[probe].max())
    near_tip = to_tip <= 0.04
    if near_tip.any() and float(excess[near_tip].min()) > 0.5 * widest:
        return None  # wide up to its end: a blob, not two legs meeting at a vertex
    # Two legs meeting at a vertex are widest only where they part; paint as wide over a long stretch is one stripe
    # wider than the line (or its width misread by a cell far in the view: a 6.5 cm T's bar read 8 cm all along),
    # unless it is nearly twice the line's width there: two legs side by side.
    plateau = to_tip[probe & (excess >= FOLD_PLATEAU_SHARE * widest)]
    if float(plateau.max() - plateau.min()) >= FOLD_PLATEAU_M and widest < FOLD_SIDE_BY_SIDE * reference:
        return None
    # Two straight legs part steadily from the vertex: halfway to where it is widest, about half as wide (a
    # junction's corner just behind a line's end widens only there).
    at_widest = float(to_tip[probe][int(np.argmax(excess[probe]))])
    halfway = int(np.argmin(np.abs(to_tip - 0.5 * at_widest)))
    if excess[halfway] < 0.25 * widest:
        return None
    return np.clip(radius - half_width, 0.0, None)


def _toward(points: np.ndarray, tip: np.ndarray) -> np.ndarray:
    """The polyline oriented so that it ends at its end nearer ``tip``."""
    return points if vector_length(points[-1] - tip) <= vector_length(points[0] - tip) else points[::-1]


def _is_fold_stub(view: BirdsEye, graph: Graph, way: tuple[int, bool], half_width: float, params: PathParams) -> bool:
    """Whether a way out of a node is a fold: it ends freely in a wedge of two legs of the line."""
    c, at_start = way
    chain = graph.chains[c]
    if (chain.end if at_start else chain.start) != FREE or len(chain.points) < 3:
        return False
    points = _oriented(chain, at_start)
    # Where it leaves the view, the wedge is judged on what is seen (a stripe cut by the border does not narrow).
    tip = _paint_end(view, points[-1], _heading(points, at_end=True, reach_m=0.1), reach_m=params.spur_m)
    if _wedge(view, points, tip, half_width, graph.fold_cues) is None:
        return False
    # A T's bar cut at a slant by the view's border narrows to the cut's corner like a fold: no fold there (as at a
    # free end), else the bar's other half is taken as the fold's leg back and the T is never asked about.
    return not _cut_by_border(view, tip, 2.0 * half_width)


def _fold(view: BirdsEye, graph: Graph, chain_index: int, walked: np.ndarray, tip: np.ndarray, half_width: float,
          before: np.ndarray | None, start_direction: float,
          hint: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, int] | None:
    """At a free end: if the stripe walked (``walked``, the part of chain ``chain_index`` the trace took, ending at the
    paint's end ``tip``) is a fold (two legs side by side, a sharp hairpin), (the way along the near leg to the
    vertex and back along the other leg to the far end of the chain, the tip, the stripe's left normal, the side
    of the way back: +1 left, -1 right); else None.

    The near leg is the one the trace came along: the other side from the leg the remembered path (``hint``) goes
    back on past the vertex, else the side of the path before the stripe (``before``), else the side of the vehicle
    (the floor frame's origin), else the one nearer the direction it came in (``start_direction``)."""
    if len(walked) < 2:
        return None
    chain = _toward(graph.chains[chain_index].points, tip)
    if len(chain) < 3 or len(walked) < 2 or _wedge(view, chain, tip, half_width, graph.fold_cues) is None:
        return None
    axis, normal = _fold_axis(chain, tip)

    def leg(points: np.ndarray, side: int) -> np.ndarray:
        # The leg's centreline: half the line's width in from the paint's edge on its side.
        tangents = row_gradient(points)
        normals = np.column_stack([-tangents[:, 1], tangents[:, 0]])
        normals /= np.maximum(norms(normals), 1e-9)[:, None]
        edge = _edge_distance(view, points, side * normals)
        return points + side * np.clip(edge - half_width, 0.0, None)[:, None] * normals

    legs = {side: leg(walked, side) for side in (1, -1)}
    by_memory = _back_side_from_memory(chain, tip, hint, {side: leg(chain, side) for side in (1, -1)})
    if by_memory:
        # The remembered path knows the way back (near the vertex the legs are too close to tell apart).
        near_side = -by_memory
    elif before is not None and len(before) >= 1:
        # Came through a node: the leg the path before it lies on.
        offset = float(np.sum((before[max(0, len(before) - 8):] - tip) @ normal))
        near_side = int(np.sign(offset))
    else:
        # Started on the stripe: the leg the vehicle (the floor frame's origin) is over, else the one whose
        # direction is nearer the way it came in.
        # Both judged on the whole stripe, the part behind the start too.
        origin = np.zeros(2)
        whole = {side: leg(chain, side) for side in (1, -1)}
        gaps = {side: float(np.min(norms(points - origin))) for side, points in whole.items()}
        near_side = 0
        if abs(gaps[1] - gaps[-1]) >= 0.005:
            near_side = 1 if gaps[1] < gaps[-1] else -1
        else:
            k = int(np.argmin(norms(chain - origin)))
            turns = {}
            for side, points in whole.items():
                j = min(k + 3, len(points) - 1)
                i = max(j - 6, 0)
                delta = points[j] - points[i]
                turns[side] = abs(_wrap(start_direction - math.atan2(delta[1], delta[0])))
            if abs(turns[1] - turns[-1]) >= math.radians(2.0):
                near_side = 1 if turns[1] < turns[-1] else -1
    if near_side == 0:
        return None
    vertex = tip - axis * half_width
    if (vertex - walked[-1]) @ axis < 0:
        vertex = walked[-1]
    near_leg = legs[near_side]
    back_leg = leg(chain, -near_side)[::-1]
    return np.concatenate([near_leg, vertex[None, :], back_leg]), tip, normal, -near_side


def _back_side_from_memory(chain: np.ndarray, tip: np.ndarray, hint: np.ndarray | None,
                           legs: dict[int, np.ndarray]) -> int:
    """The side (+1 left, -1 right) of the fold's leg that the remembered path runs back on past the vertex (by 1 cm
    at least), or 0."""
    if hint is None or len(hint) < 3:
        return 0
    k = int(np.argmin(norms(hint - tip)))
    after = hint[k:]
    if len(after) < 2 or _length(after) < 0.15 or vector_length(hint[k] - tip) > 0.1:
        return 0
    start, vec = after[:-1], step_vectors(after)
    lengths2 = np.maximum(row_dots(vec, vec), 1e-12)

    def gap(point: np.ndarray) -> float:
        t = np.clip(row_dots(point - start, vec) / lengths2, 0.0, 1.0)
        return float(norms(start + t[:, None] * vec - point).min())

    to_tip = norms(chain - tip)
    gaps = {}
    for side, points in legs.items():
        far = points[to_tip >= 0.08]
        if not len(far):
            return 0
        gaps[side] = float(np.mean([gap(p) for p in far]))
    if abs(gaps[1] - gaps[-1]) < 0.01:
        return 0
    return 1 if gaps[1] < gaps[-1] else -1


def _fold_axis(chain: np.ndarray, tip: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(unit direction toward the tip, its left normal) of a fold's stripe (``chain`` ending near ``tip``), over its
    last 20 cm."""
    to_tip = norms(step_vectors(np.concatenate([chain, tip[None, :]])))[::-1].cumsum()[::-1]
    far = int(np.argmin(np.abs(to_tip - min(0.2, float(to_tip[0])))))
    axis = tip - chain[far]
    axis = axis / max(vector_length(axis), 1e-9)
    return axis, np.array([-axis[1], axis[0]])


def _leaving_fold(view: BirdsEye, graph: Graph, index: int, exit_end: int, start: np.ndarray, half_width: float,
                  params: PathParams) -> tuple[np.ndarray, np.ndarray, int] | None:
    """When the trace starts on a fold's stripe walking away from the vertex (the vehicle over the vertex, on its
    way back), (tip, normal, side of the leg the start is on: 0 when too near the vertex to tell) so that at the
    node where the legs part the way on is that leg, not the one the vehicle came along; None when it is not a
    fold."""
    chain = graph.chains[index]
    behind = chain.start if exit_end == chain.end else chain.end
    if exit_end == FREE or behind != FREE or len(chain.points) < 3:
        return None
    points = chain.points if chain.end == FREE else chain.points[::-1]  # toward the free end (the vertex)
    tip = _paint_end(view, points[-1], _heading(points, at_end=True, reach_m=0.1), reach_m=params.spur_m)
    if _wedge(view, points, tip, half_width, graph.fold_cues) is None:
        return None
    _, normal = _fold_axis(points, tip)
    offset = float((start - tip) @ normal)
    return tip, normal, int(np.sign(offset)) if abs(offset) >= 0.005 else 0


def _edge_distance(view: BirdsEye, points: np.ndarray, directions: np.ndarray, reach_m: float = 0.3) -> np.ndarray:
    """(N,) how far from each point along its unit direction the paint goes on (m, to the last paint cell)."""
    steps = np.arange(1, int(reach_m / view.cell_m) + 1) * view.cell_m
    probes = points[:, None, :] + steps[None, :, None] * directions[:, None, :]
    cells = view.nearest_cells(probes.reshape(-1, 2))
    paint = _painted(view, cells).reshape(len(points), len(steps))
    first_gap = np.where(paint.all(axis=1), len(steps), np.argmin(paint, axis=1))
    return np.where(first_gap > 0, steps[np.maximum(first_gap - 1, 0)], 0.0) + 0.5 * view.cell_m


def _way_along(graph: Graph, ways: list[tuple[int, bool]], hint: np.ndarray) -> tuple[int, bool] | None:
    """Of the ways out of a node, the one whose first 15 cm run nearest the polyline ``hint`` (by 1 cm at least)."""
    if len(hint) < 2:
        return None
    start, vec = hint[:-1], step_vectors(hint)
    lengths2 = np.maximum(row_dots(vec, vec), 1e-12)

    def gap(point: np.ndarray) -> float:
        t = np.clip(row_dots(point - start, vec) / lengths2, 0.0, 1.0)
        return float(norms(start + t[:, None] * vec - point).min())

    scored = []
    for c, at_start in ways:
        points = _oriented(graph.chains[c], at_start)
        along = arc_lengths(points)
        near = points[(along >= 0.05) & (along <= 0.15)]
        if len(near):
            scored.append((float(np.mean([gap(p) for p in near])), (c, at_start)))
    scored.sort(key=lambda item: item[0])
    if len(scored) >= 2 and scored[1][0] - scored[0][0] >= 0.01:
        return scored[0][1]
    return None


def _way_on_side(graph: Graph, node: int, ways: list[tuple[int, bool]],
                 fold_line: tuple[np.ndarray, np.ndarray, int]) -> tuple[int, bool] | None:
    """Of the ways out of ``node``, the one furthest on the side ``fold_line`` names (tip, normal, side)."""
    tip, normal, side = fold_line
    if side == 0:
        return None
    best, best_offset = None, 0.0
    for c, at_start in ways:
        points = _oriented(graph.chains[c], at_start)
        along = arc_lengths(points)
        probe = points[min(int(along.searchsorted(0.1)), len(points) - 1)]
        offset = side * float((probe - tip) @ normal)
        if offset > best_offset:
            best, best_offset = (c, at_start), offset
    return best


BORDER_TRIM_CELLS = 6  # where the image border cuts a stripe, its skeleton bends toward the cut's far corner


def _trim_at_border(view: BirdsEye, points: np.ndarray) -> np.ndarray:
    """The path without its last points near the edge of the view (at least two points are kept)."""
    inside = view.seen_at(points, margin_cells=BORDER_TRIM_CELLS)
    keep = len(points)
    while keep > 2 and not inside[keep - 1]:
        keep -= 1
    return points[:keep]


def _cut_before(points: np.ndarray, point: np.ndarray) -> np.ndarray:
    """The polyline from ``point``'s projection on it onward."""
    start, vec = points[:-1], step_vectors(points)
    t = row_dots(point - start, vec) / np.maximum(row_dots(vec, vec), 1e-12)
    t = np.minimum(np.maximum(t, 0.0), 1.0)
    nearest = start + t[:, None] * vec
    i = int(norms(nearest - point).argmin())
    return np.concatenate([nearest[i][None, :], points[i + 1:]])


def unfold(points: np.ndarray, max_turn_deg: float = 160.0) -> np.ndarray:
    """The polyline without the points where it folds back on itself (turns by more than ``max_turn_deg`` from one
    segment to the next: skeleton pieces joined the wrong way round)."""
    pts = points
    limit = math.cos(math.radians(max_turn_deg))
    while len(pts) >= 3:
        step = step_vectors(pts)
        a, b = step[:-1], step[1:]
        lengths = norms(step)
        cos = row_dots(a, b) / np.maximum(lengths[:-1] * lengths[1:], 1e-12)
        folds = (cos < limit).nonzero()[0]
        if len(folds) == 0:
            break
        pts = np.delete(pts, folds[0] + 1, axis=0)
    return pts


def _length(points: np.ndarray) -> float:
    return float(norms(step_vectors(points)).sum()) if len(points) > 1 else 0.0


def _dedupe(points: np.ndarray) -> np.ndarray:
    if len(points) < 2:
        return points
    keep = np.concatenate([[True], norms(step_vectors(points)) > 1e-6])
    return points[keep]


def _branch(view: BirdsEye, graph: Graph, chain_index: int, at_start: bool, incoming: float,
            params: PathParams) -> Branch:
    chain = graph.chains[chain_index]
    points = _oriented(chain, at_start)
    length = chain.length_m
    along = arc_lengths(points)
    # From a little way out of the node (the skeleton bends inside it) to branch_probe_m along the branch.
    near = min(int(along.searchsorted(0.04)), len(points) - 2)
    far = max(min(int(along.searchsorted(params.branch_probe_m)), len(points) - 1), near + 1)
    delta = points[far] - points[near]
    direction = math.atan2(delta[1], delta[0])
    far_end = chain.end if at_start else chain.start
    out_of_view = far_end == FREE and _runs_out_of_view(view, points[-1], _heading(points, True, 0.1), 0.05)
    return Branch(direction, _wrap(direction - incoming), length, out_of_view)


STRAIGHT_BACK_M = 0.15  # the way in is seen from this far before a branching point's node ...
STRAIGHT_BASE_M = 0.2  # ... its direction taken over this much more of it ...
STRAIGHT_CHORD_M = 0.25  # ... and each branch's point this far along it, for a branch within
STRAIGHT_CANDIDATE_DEG = 60.0  # this of the way in at the node (a narrow Y's ways read up to 50 degrees off there)


def _with_straight_offs(tail: np.ndarray, graph: Graph, ways: list[tuple[int, bool]],
                        branches: tuple[Branch, ...]) -> tuple[Branch, ...]:
    """``branches`` (the ways on from a node, in ``ways``' order) with ``straight_off_rad`` measured, where the way in
    (``tail``, ending beside the node) is long enough; else as they are."""
    back = tail[::-1]
    along = arc_lengths(back)
    if along[-1] < STRAIGHT_BACK_M + STRAIGHT_BASE_M:
        return branches
    seen_from = point_along(back, along, STRAIGHT_BACK_M)
    way_in = seen_from - point_along(back, along, STRAIGHT_BACK_M + STRAIGHT_BASE_M)
    way_in_rad = math.atan2(way_in[1], way_in[0])
    measured = []
    for (c, at_start), branch in zip(ways, branches):
        if abs(branch.angle_rad) > math.radians(STRAIGHT_CANDIDATE_DEG):
            measured.append(branch)  # it turns off or back: from a point behind the node, its chord may point ahead
            continue
        points = _oriented(graph.chains[c], at_start)
        branch_along = arc_lengths(points)
        chord = point_along(points, branch_along, min(STRAIGHT_CHORD_M, float(branch_along[-1]))) - seen_from
        measured.append(replace(branch, straight_off_rad=_wrap(math.atan2(chord[1], chord[0]) - way_in_rad)))
    return tuple(measured)


BRIDGE_FAN_DEG = 25.0  # across a gap the paint is looked for this far either side of the way there


@functools.lru_cache(maxsize=8)
def _bridge_fan(cell_m: float, gap_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The probes _bridge looks at, nearest first: (M,) distance ahead (m), (M,) offset across (m, nearest the axis
    first at each distance), (M,) the distance's rank. Read-only arrays."""
    distances, offsets, ranks = [], [], []
    for rank, distance in enumerate(np.arange(2.0 * cell_m, gap_m + cell_m / 2, cell_m)):
        half_width = distance * math.tan(math.radians(BRIDGE_FAN_DEG))
        across = np.arange(-half_width, half_width + cell_m / 2, cell_m)
        across = across[np.argsort(np.abs(across))]
        distances.append(np.full(len(across), distance))
        offsets.append(across)
        ranks.append(np.full(len(across), rank))
    fan = (np.concatenate(distances), np.concatenate(offsets), np.concatenate(ranks))
    for array in fan:
        array.flags.writeable = False
    return fan


def _bridge(view: BirdsEye, graph: Graph, point: np.ndarray, direction: float, visited: set[int],
            params: PathParams) -> tuple[int | None, int, np.ndarray] | None:
    """Across a gap: the paint nearest ahead of ``point`` (within ``gap_m``, 25 degrees either side of
    ``direction``), and there (chain index, point index, its point (1, 2)) of the skeleton chain it belongs to, or
    (None, 0, (2, 2) middle and far side of the blob) when it has none; None when there is no paint ahead."""
    landing = _landing(view, point, direction, params)
    if landing is None:
        return None
    unit = np.array([math.cos(direction), math.sin(direction)])
    candidates = [index for index in range(len(graph.chains)) if index not in visited]
    if candidates:
        points = np.vstack([graph.chains[index].points for index in candidates])
        owner = np.repeat(np.arange(len(candidates)), [len(graph.chains[index].points) for index in candidates])
        gaps = norms(points - landing)
        nearest = int(gaps.argmin())  # the first of equals: the lowest chain index, then its first point
        if gaps[nearest] <= 0.07:
            first = int(owner.searchsorted(owner[nearest]))
            index, k = candidates[owner[nearest]], nearest - first
            return index, k, graph.chains[index].points[k][None, :]
    if _same_blob(view, point, landing):
        return None  # the paint it left (a stripe curving round within the fan), not a dash across a gap
    blob = _blob_along(view, landing, unit)
    return None if blob is None else (None, 0, blob)


def _same_blob(view: BirdsEye, a: np.ndarray, b: np.ndarray) -> bool:
    """Whether floor points ``a`` and ``b`` lie on one connected piece of paint."""
    count, labels = view.blobs
    cells = view.nearest_cells(np.vstack([a, b]))
    rows, cols = labels.shape
    if not ((cells >= 0).all() and (cells[:, 0] < rows).all() and (cells[:, 1] < cols).all()):
        return False
    first, second = labels[cells[0, 0], cells[0, 1]], labels[cells[1, 0], cells[1, 1]]
    return bool(first > 0 and first == second)


def _landing(view: BirdsEye, point: np.ndarray, direction: float, params: PathParams) -> np.ndarray | None:
    """(2,) the paint nearest ahead of ``point`` within ``gap_m`` and 25 degrees either side of ``direction``
    (rad), or None."""
    landing = _landings(view, point[None, :], np.array([direction]), params)[0]
    return None if np.isnan(landing[0]) else landing


def _landings(view: BirdsEye, points: np.ndarray, directions: np.ndarray, params: PathParams) -> np.ndarray:
    """(S, 2): for each of the (S, 2) points and (S,) directions (rad), ``_landing`` (NaN where none)."""
    units = _units(directions)
    normals = np.empty_like(units)
    normals[:, 0], normals[:, 1] = -units[:, 1], units[:, 0]
    distances, offsets, _ = _bridge_fan(view.cell_m, params.gap_m)
    probes = points[:, None, :] + distances[None, :, None] * units[:, None, :] + offsets[None, :, None] * normals[:, None, :]
    painted = _painted(view, view.nearest_cells(probes.reshape(-1, 2))).reshape(len(points), -1)
    # The fan is ordered by distance, then by offset from the axis: the first hit is the nearest paint ahead.
    first = painted.argmax(axis=1)
    landings = probes[np.arange(len(points)), first]
    landings[~painted.any(axis=1)] = np.nan
    return landings


def _units(directions: np.ndarray) -> np.ndarray:
    """(S,) directions (rad) -> (S, 2) unit vectors (cos, sin)."""
    units = np.empty((len(directions), 2))
    units[:, 0], units[:, 1] = np.cos(directions), np.sin(directions)
    return units


def _paint_ends(view: BirdsEye, points: np.ndarray, directions: np.ndarray, reach_m: float) -> np.ndarray:
    """(S, 2): for each of the (S, 2) points and (S,) directions (rad), ``_paint_end``."""
    units = _units(directions)
    distances = _steps_ahead(view.cell_m, reach_m)
    probes = points[:, None, :] + distances[None, :, None] * units[:, None, :]
    painted = _painted(view, view.nearest_cells(probes.reshape(-1, 2))).reshape(len(points), -1)
    reach = np.where(painted.all(axis=1), len(distances), painted.argmin(axis=1))
    return points + np.where(reach > 0, distances[np.maximum(reach - 1, 0)], 0.0)[:, None] * units


def _blob_along(view: BirdsEye, landing: np.ndarray, unit: np.ndarray) -> np.ndarray | None:
    """(2, 2): the middle and the far side (along ``unit``) of the paint blob at ``landing``, or None."""
    cell = view.nearest_cells(landing[None, :])[0]
    count, labels = view.blobs
    label = labels[cell[0], cell[1]]
    if label <= 0:
        return None
    members = view.to_floor(np.argwhere(labels == label).astype(float))
    middle = members.mean(axis=0)
    far = middle + unit * max(float(np.max((members - middle) @ unit)), 0.0)
    if vector_length(far - landing) < view.cell_m:
        far = landing + unit * view.cell_m
    return np.vstack([middle, far])
