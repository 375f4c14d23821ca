"""Settings of the camera_sim service (defaults here; ``default.yaml``, env MAVLINE_CAMERA_SIM_<FIELD>, --field)."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

from common.track import load_track


class Renderer(enum.StrEnum):
    """How the onboard camera's image is made (the same picture either way: services/camera_sim/floor_render.py)."""

    FLOOR_WARP = "floor_warp"  # one perspective warp of the floor texture, boxes drawn on top: about 1.3 ms a frame
    TINY = "tiny"  # pybullet's TinyRenderer, the reference: about 15-20 ms a frame at 320 x 240


class Clock(enum.StrEnum):
    """How simulation time relates to wall time."""

    REALTIME = "realtime"  # paced to the wall clock; commands are used whenever they arrive
    LOCKSTEP = "lockstep"  # frame N waits for the cmd_vel answering frame N; as fast as the services allow


@dataclass(frozen=True)
class SimSettings:
    """Everything the simulator can be told. Units are in the names; times of the flight are sim time."""

    world: str = field(default="env1", metadata={"help": "built-in world (env1, env2) or a track file path"})
    clock: str = field(default="realtime", metadata={"help": "realtime or lockstep"})
    physics_hz: int = field(default=240, metadata={"help": "physics (and inner controller) rate, >= 240"})
    camera_hz: float = field(default=30.0, metadata={"help": "camera frame rate in sim time"})
    width: int = field(default=320, metadata={"help": "image width, pixels"})
    height: int = field(default=240, metadata={"help": "image height, pixels"})
    hfov_deg: float = field(default=70.0, metadata={"help": "horizontal field of view, degrees"})
    pitch_deg: float = field(default=70.0, metadata={"help": "camera pitch below the body's horizontal, degrees"})
    camera_drop_m: float = field(default=0.05, metadata={"help": "camera mount below the body centre, m"})
    altitude_m: float = field(default=1.0, metadata={"help": "flight altitude of the body centre above the floor, m"})
    min_altitude_m: float = field(default=0.3, metadata={"help": "lowest altitude a vz command can take it to, m"})
    max_altitude_m: float = field(default=3.0, metadata={"help": "highest altitude a vz command can take it to, m"})
    takeoff_speed_mps: float = field(default=0.5, metadata={"help": "climb rate of the take-off, m/s"})
    landing_speed_mps: float = field(default=0.3, metadata={"help": "descent rate of the landing, m/s"})
    follow_tolerance_m: float = field(default=0.03, metadata={"help": "take-off ends within this of the altitude"})
    max_tilt_deg: float = field(default=20.0, metadata={"help": "tilt limit of the controller, degrees"})
    max_speed_mps: float = field(default=1.0, metadata={"help": "horizontal speed limit of commands, m/s"})
    max_climb_mps: float = field(default=0.5, metadata={"help": "vertical speed limit, m/s"})
    max_yaw_rate_rps: float = field(default=1.5, metadata={"help": "yaw-rate limit of commands, rad/s"})
    drag_n_per_mps: float = field(default=0.25, metadata={"help": "linear drag force per m/s of velocity, N s/m"})
    crash_speed_mps: float = field(default=1.0, metadata={"help": "touching the floor faster than this is a crash"})
    lockstep_timeout_s: float = field(default=1.0, metadata={"help": "lockstep: wall time to wait for a frame's cmd"})
    failsafe_s: float = field(default=0.5, metadata={
        "help": "realtime: no cmd_vel for this long (wall s) while following -> hover"})
    realtime_settle_s: float = field(default=0.003, metadata={
        "help": "realtime: wall s from publishing a frame to computing the next (commands are taken meanwhile)"})
    max_flight_s: float | None = field(default=None, metadata={"help": "sim time after which it lands; none = no limit"})
    wait_for_services_s: float = field(default=10.0, metadata={"help": "wall time to wait for detector and navigator"})
    end_state_hz: float = field(default=2.0, metadata={"help": "state rate once the flight is over (landed/crashed)"})
    image_noise_std: float = field(default=0.0, metadata={"help": "Gaussian pixel noise, std dev in 0-255 units"})
    seed: int = field(default=0, metadata={"help": "seed of every random draw of the simulator"})
    renderer: str = field(default="floor_warp", metadata={"help": "camera renderer: floor_warp or tiny"})
    render_process: bool = field(default=False, metadata={
        "help": "render the camera in a process of its own (its render does not hold this one's GIL)"})

    def validate(self) -> None:
        """Raise ValueError naming the first bad setting; a world that does not load is one (TrackError)."""
        self.check_ranges()
        load_track(self.world)  # TrackError is a ValueError: one line naming the file and the field

    def check_ranges(self) -> None:
        """Raise ValueError naming the first setting that is out of range (the world is not looked at)."""
        if self.clock not in tuple(Clock):
            raise ValueError(f"clock {self.clock!r}: choose one of {', '.join(Clock)}")
        if self.renderer not in tuple(Renderer):
            raise ValueError(f"renderer {self.renderer!r}: choose one of {', '.join(Renderer)}")
        if self.physics_hz < 240:
            raise ValueError(f"physics_hz {self.physics_hz}: must be >= 240 (the attitude loop needs it)")
        if not 0.0 < self.camera_hz <= self.physics_hz:
            raise ValueError(f"camera_hz {self.camera_hz}: must be in (0, physics_hz]")
        if not (16 <= self.width <= 4096 and 16 <= self.height <= 4096):
            raise ValueError(f"image size {self.width}x{self.height}: each side must be in 16..4096")
        if not 10.0 <= self.hfov_deg <= 150.0:
            raise ValueError(f"hfov_deg {self.hfov_deg}: must be in [10, 150]")
        if not 0.0 <= self.pitch_deg <= 90.0:
            raise ValueError(f"pitch_deg {self.pitch_deg}: must be in [0, 90]")
        if not 0.0 <= self.camera_drop_m <= 0.2:
            raise ValueError(f"camera_drop_m {self.camera_drop_m}: must be in [0, 0.2]")
        if not 0.0 < self.min_altitude_m <= self.altitude_m <= self.max_altitude_m:
            raise ValueError(f"altitudes: need 0 < min_altitude_m ({self.min_altitude_m}) <= altitude_m "
                             f"({self.altitude_m}) <= max_altitude_m ({self.max_altitude_m})")
        if not 0.0 < self.max_tilt_deg <= 45.0:
            raise ValueError(f"max_tilt_deg {self.max_tilt_deg}: must be in (0, 45]")
        positive = ("takeoff_speed_mps", "landing_speed_mps", "follow_tolerance_m", "max_speed_mps", "max_climb_mps",
                    "max_yaw_rate_rps", "crash_speed_mps", "lockstep_timeout_s", "failsafe_s", "end_state_hz")
        for name in positive:
            if getattr(self, name) <= 0.0:
                raise ValueError(f"{name} {getattr(self, name)}: must be > 0")
        if self.landing_speed_mps >= self.crash_speed_mps:
            raise ValueError(f"landing_speed_mps {self.landing_speed_mps}: must be below crash_speed_mps "
                             f"({self.crash_speed_mps}) or every landing is a crash")
        for name in ("drag_n_per_mps", "wait_for_services_s", "image_noise_std"):
            if getattr(self, name) < 0.0:
                raise ValueError(f"{name} {getattr(self, name)}: must be >= 0")
        if not 0.0 <= self.realtime_settle_s < 1.0 / self.camera_hz:
            raise ValueError(f"realtime_settle_s {self.realtime_settle_s}: must be in [0, one frame period "
                             f"({1.0 / self.camera_hz:g} s))")
        if self.max_flight_s is not None and self.max_flight_s <= 0.0:
            raise ValueError(f"max_flight_s {self.max_flight_s}: must be > 0 (or none)")
