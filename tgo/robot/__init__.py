"""The robot: URDF reading, forward and differential kinematics, body spheres and their fit, inverse kinematics."""
