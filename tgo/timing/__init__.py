"""Plans a robot can run: velocity and acceleration limits, time-optimal timing of a planned path
(TOPP-RA), the checks of the timed trajectory, and the files controllers read (CSV, NPZ, ROS bags)."""
