schema_version: 3
setup: eye-to-hand
device: arm
stations:
- name: s00
  target2cam_m_rad: [0.04099554, -0.014760659, 0.260002439, -0.15410737, 0.882596779, 1.456410753]
- name: s01
  target2cam_m_rad: [0.089261656, 0.0021104, 0.307537205, 0.269437984, 1.083339074, 1.331586001]
- name: s02
  target2cam_m_rad: [0.089245979, -0.001292741, 0.30788721, 1.108183532, 0.282483512, 1.507698904]
- name: s03
  target2cam_m_rad: [-0.040575545, 0.015883799, 0.258856346, 0.161691507, -0.874309361, 1.459158305]
- name: s04
  target2cam_m_rad: [-0.089798208, -0.001003477, 0.306668044, -0.263355807, -1.084095558, 1.336990352]
- name: s05
  target2cam_m_rad: [-0.089350855, 0.002139353, 0.307358779, -1.111635388, -0.273746862, 1.508256552]
- name: s06
  target2cam_m_rad: [-0.068032695, 0.006216817, 0.285011824, 1.034307376, -0.070584292, -1.487466403]
- name: s07
  target2cam_m_rad: [-0.095860788, 0.014068518, 0.325469976, 0.993966775, -0.382633513, -1.227876326]
- name: s08
  target2cam_m_rad: [-0.069340893, -0.005578539, 0.285690848, 0.071568197, -1.027051549, -1.407115808]
- name: s09
  target2cam_m_rad: [0.065806646, -0.005976531, 0.28365098, -1.028027133, 0.056685609, -1.488064412]
- name: s10
  target2cam_m_rad: [0.092740353, -0.010140677, 0.326406739, -1.008745928, 0.377396621, -1.283194544]
- name: s11
  target2cam_m_rad: [0.067103351, 0.006609183, 0.284402415, -0.065653375, 1.01854065, -1.406941539]
pairs:
- [0, 7]
- [0, 9]
- [1, 6]
- [1, 9]
- [1, 10]
- [2, 8]
- [2, 11]
- [3, 6]
- [3, 10]
- [4, 6]
- [4, 7]
- [4, 9]
- [4, 10]
- [5, 8]
- [5, 11]
made_for:
  target: {type: charuco, columns: 8, rows: 6, square_size_m: 0.03, marker_size_m: 0.022, dictionary: DICT_5X5_100, legacy_pattern: false,
    origin: center, margin_m: 0.01}
  camera:
    camera_matrix:
    - [905.0, 0.0, 641.3]
    - [0.0, 904.2, 397.8]
    - [0.0, 0.0, 1.0]
    dist_coeffs: [-0.09, 0.06, 0.0003, -0.0002, -0.01]
    image_size: [1280, 800]
  frames: [cam2base, target2gripper]
  hand_eye_m_rad: [0.95, 0.0, 0.55, -1.461515, -1.461515, 1.023364]
  fixed_m_rad: [0.004, -0.003, 0.015, -3.125897542, -0.313635954, -0.0]
  distance_m: 0.4
  cell: hecal.cell/world.yaml
constraints:
  margin_px: 20.0
  min_distance_m: 0.25
  max_distance_m: 0.8
  min_view_angle_rad: 0.17453292519943295
  max_view_angle_rad: 0.7853981633974483
  min_separation_rad: 0.17453292519943295
  min_spacing_m: 0.05
  reach_min_m: 0.2
  reach_max_m: 0.85
  workspace_min_m: [-0.85, -0.85, -0.1]
  workspace_max_m: [0.85, 0.85, 1.0]
  floor_z_m: 0.05
  floor_clearance_m: 0.0
  max_flange_elevation_rad: 1.05
  arm_kinematics: ur5e
predicted:
  noise: {robot_rotation_rad: 0.0005, robot_translation_m: 0.0005, camera_rotation_rad: 0.0005, camera_translation_m: 5.0e-05,
    camera_noise_reference_distance_m: 0.4}
  translation_weight_rad2_per_m2: 1.0
  bound_rotation_rad: 0.00019516110018479843
  bound_translation_m: 0.00016240821966586295
  start_ring_bound_rotation_rad: 0.00031417997982229534
  start_ring_bound_translation_m: 0.000239447089002075
  verdict: unique
  message: 'unique: motions 3->9 and 4->5 rotate about axes 87.7 deg apart'
  axis_separation_rad: 1.5305382471959825
  optimiser: {iterations: 100, message: Iteration limit reached, objective_start: 1.5604396815270552e-07, objective: 6.446428484037613e-08}
  monte_carlo: {trials: 100, method: ml, failed: 0, seed: 0, rms_rotation_rad: 0.0001812675204277671, rms_translation_m: 0.0001577517354701864}
travel: {time_s: 21.99959260503958, translation_m: 0.7107026633783659, rotation_rad: 10.99979630251979, unordered_time_s: 64.49091325074077}
