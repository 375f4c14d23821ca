# camera_sim defaults (fields of services/camera_sim/settings.py). Overridden by --config FILE, then by
# MAVLINE_CAMERA_SIM_<FIELD> environment variables, then by --field-name on the command line.
world: env1                 # built-in world (env1, env2) or the path of a mavline-track/1 file
clock: realtime             # realtime (paced to the wall clock) or lockstep (frame N waits for the cmd_vel of frame N)
physics_hz: 240             # physics and inner-controller rate; >= 240 for the attitude loop
camera_hz: 30.0             # camera frames per second of sim time
width: 320                  # image width, pixels
height: 240                 # image height, pixels
hfov_deg: 70.0              # horizontal field of view (vertical follows from 4:3: 55.4 deg)
pitch_deg: 70.0             # mount pitch below horizontal: from 1 m it sees the floor from 0.13 m behind to 1.04 m ahead
camera_drop_m: 0.05         # camera below the body centre (at 1.00 m altitude the lens is at 0.95 m)
altitude_m: 1.0             # flight altitude of the body centre, as the paper's 1 m
min_altitude_m: 0.3         # vz commands cannot take it lower than this
max_altitude_m: 3.0         # ... nor higher than this
takeoff_speed_mps: 0.5      # climb rate of the take-off
landing_speed_mps: 0.3      # descent rate of the landing (touchdown at this speed)
follow_tolerance_m: 0.03    # take-off ends (FOLLOW) within this of altitude_m
max_tilt_deg: 20.0          # tilt limit of the velocity controller
max_speed_mps: 1.0          # horizontal speed commands are clamped to this
max_climb_mps: 0.5          # vertical speed limit, up and down
max_yaw_rate_rps: 1.5       # yaw-rate commands are clamped to this
drag_n_per_mps: 0.25        # linear drag: IRIS rotor drag 8.06e-5 x ~790 rad/s x 4 rotors
crash_speed_mps: 1.0        # touching the floor faster than this is a crash, not a landing
lockstep_timeout_s: 1.0     # lockstep: wall time to wait for a frame's cmd_vel before going on with the last one
failsafe_s: 0.5             # realtime: no cmd_vel for this long (wall) while following -> hover; lockstep hovers at the first timed-out frame
realtime_settle_s: 0.003     # realtime: wall time after publishing a frame (its delivery) before computing the next
max_flight_s: null          # sim seconds after which it lands by itself; null = no limit
wait_for_services_s: 10.0   # wall time to wait for the detector and navigator before taking off anyway
end_state_hz: 2.0           # state rate after the flight is over (landed or crashed)
image_noise_std: 0.0        # Gaussian pixel noise (std dev, 0-255 units); 0 = clean images
seed: 0                     # seed of every random draw (image noise)
renderer: floor_warp        # floor_warp (the floor texture warped, boxes on top: the same picture, 15x cheaper or more) or tiny (pybullet's TinyRenderer)
render_process: false       # render the camera in a second process, beside the physics and publishing
