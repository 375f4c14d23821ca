"""The detector service: camera frames in, line detections and directions out, over Zenoh.

Subscribes:
    mav/<id>/camera/image   CameraImage     the newest two held: a slow detector skips to the newest frame (it
                                            never works a backlog), but never skips a lockstep frame, whose answer
                                            camera_sim waits for with the next frame already sent; invalid frames
                                            and frames whose seq is not above the last one processed (replays) are
                                            dropped and counted
    mav/<id>/alive/*        liveliness      logged; a camera_sim that comes back (restarted) is a new stream, taken
                                            from its frame 0
Publishes, once per processed frame, with that frame's ``frame_seq`` and ``stamp_ns``:
    mav/<id>/line           LineDetection   raw and Kalman-filtered centroid (px), angle, segment count, proc_ms;
                                            the floor path, its Kalman state, the capture odometry, branch choices
    mav/<id>/direction      Direction       forward, left, right, search or end

Configuration (``services/detector/default.yaml``, ``--config FILE``, ``MAVLINE_DETECTOR_<KEY>``, ``--<key>``):
    line_colour (a preset: yellow, orange, red, green, blue, white, black; or hsv)   the tape's colour
    hsv_lower, hsv_upper, hsv_lower2, hsv_upper2       colour band(s) of the line (none = the preset's)
    colour_hue_deg, colour_chroma_min, colour_contrast_min, colour_window_frac   the preset's adaptive thresholds
    morph_kernel_px, erode_iterations, dilate_iterations
    canny_low, canny_high
    hough_rho_px, hough_theta_deg, hough_threshold, hough_min_line_length_px, hough_max_line_gap_px
    border_margin_px, strand_gap_px                    mask geometry for the end-of-line decision
    kalman_process_var, kalman_measurement_var, max_predict_frames, max_frame_gap_s
    dead_band_frac, end_row_frac, end_entry_row_frac, end_confirm_frames
plus the connection options every service takes (``--id``, ``--mode``, ``--connect``, ``--listen``, ...).
Every setting is described in ``docs/detector.md``.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

from common import topics
from common.messages import CameraImage, Direction
from common.node import Node, service_main
from services.detector.pipeline import Capture, LineDetector
from services.detector.settings import DEFAULTS_FILE, DetectorSettings

log = logging.getLogger(__name__)

INBOX_TIMEOUT_S = 0.1  # how often the loop checks whether the node is stopping
# Lockstep has two frames in flight (N+1 is sent before N is answered): when the loop is slow to come back for N,
# N+1 is already there, and a newest-only inbox would have dropped N, stalling the simulation for its timeout.
FRAMES_HELD = 2


def run(node: Node, settings: DetectorSettings) -> int:
    """Process camera frames until the node stops; returns the exit code (0)."""
    frames = node.subscribe(topics.CAMERA_IMAGE, latest_only=True, keep=FRAMES_HELD)
    alive = node.watch_services()
    line_publisher = node.publisher(topics.LINE)
    direction_publisher = node.publisher(topics.DIRECTION)
    detector = LineDetector(settings)
    seq = 0
    while node.running:
        received = node.inbox.get(timeout_s=INBOX_TIMEOUT_S)
        if received is not None and received.name == alive:
            change = node.presence_change(received)
            if change is not None:
                log.log(logging.INFO if change.up else logging.WARNING, "%s", change.describe())
            continue
        if received is None or received.name != frames:
            continue
        frame = node.decode_new(topics.CAMERA_IMAGE, received)
        if not isinstance(frame, CameraImage):
            continue  # invalid or a replay: already counted and logged by the node
        if not frame.lockstep and node.inbox.newer_waiting(frames):
            continue  # behind the camera: the newer frame is the one to answer
        result = detector.process(frame.to_array(), frame.seq, frame.stamp_ns,
                                  Capture.of(frame, detector.mount_offset_m))
        line_publisher.put(result.line_message(seq))
        direction_publisher.put(Direction(seq, frame.seq, frame.stamp_ns, result.command))
        if seq == 0:
            log.info("first frame %d (%dx%d): %s", frame.seq, frame.width, frame.height, result.command.value)
        if result.decision is not None:
            log.info("frame %d: branching point %d, %.2f m ahead: %s", frame.seq, result.decision.number,
                     result.decision.position[0], result.decision.choice)
        seq += 1
    log.info("processed %d frames", seq)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    # The loop blocks on its inbox right after the frame's two puts: Zenoh may send them then (common/transmit.py).
    return service_main("detector", DetectorSettings, run, argv, defaults_file=DEFAULTS_FILE,
                        description="Yellow-line detector: camera frames in, line and direction out.",
                        batch_transmit=True)
