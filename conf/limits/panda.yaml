# The Franka Panda's joint limits from Franka's "Robot and interface specifications" (FCI docs):
# velocities as in the URDF, accelerations that the URDF cannot carry. Use with
#   tgo plan --robot panda ... --limits conf/limits/panda.yaml
velocity: {panda_joint1: 2.175, panda_joint2: 2.175, panda_joint3: 2.175, panda_joint4: 2.175,
           panda_joint5: 2.61, panda_joint6: 2.61, panda_joint7: 2.61}          # rad/s
acceleration: {panda_joint1: 15.0, panda_joint2: 7.5, panda_joint3: 10.0, panda_joint4: 12.5,
               panda_joint5: 15.0, panda_joint6: 20.0, panda_joint7: 20.0}      # rad/s²
