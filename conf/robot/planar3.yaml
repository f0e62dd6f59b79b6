name: planar3
