"""The demonstrations: reading (arrays and ROS bags), DTW time alignment, and their conditional distribution."""
