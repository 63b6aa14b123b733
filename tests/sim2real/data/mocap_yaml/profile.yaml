# A lab rig: custom odometry names per drone, one log each; the evader from motion capture.
name: lab-rig
odom: /state_estimation/odom
cloud: /lidar/points_body
twist_frame: world
lidar_offset: [0.0, 0.0, 0.09]
drones:
  0: {log: uav0}
  1: {log: uav1, odom: /uav1/state_estimation/odom}
  2: {log: mocap, pose: /vrpn_client_node/evader/pose}
