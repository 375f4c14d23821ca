# Navigator defaults (fields of services/navigator/settings.py). Overridden by --config FILE, then by
# MAVLINE_NAVIGATOR_<FIELD> environment variables, then by --field-name on the command line.
policy: paper              # paper (Soh & Ho) or proportional
speed_mps: 0.2             # forward speed of both policies; the paper flew 0.05 m/s (env1's 22 m would take 7 min)
yaw_rate_rps: 0.4          # LEFT / RIGHT: turn on the spot at this rate
search_yaw_rate_rps: 0.2   # SEARCH / END: slow yaw toward where the line was last seen
end_search_s: 5.0          # sim seconds of searching at the end of the line before asking to land
search_timeout_s: 10.0     # sim seconds with the line lost before asking to land
side_deadband: 0.05        # centroid offset (fraction of half-width) that still counts as centred
prop_max_yaw_rate_rps: 0.8
prop_offset_gain_rps: 0.6
prop_angle_gain: 1.0
prop_lateral_gain_mps: 0.15
prop_slowdown: 0.7
line_max_age_s: 0.2
line_wait_s: 0.02          # proportional: a Direction waits this long (wall) for its frame's LineDetection
repeat_rate_hz: 20.0       # wall-clock repetition while directions stop (camera_sim hovers after 0.5 s without)
silence_timeout_s: 0.3     # after this much wall time without a direction, repeat zero velocity instead
