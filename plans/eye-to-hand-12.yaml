schema_version: 2
setup: eye-to-hand
device: arm
stations:
- name: s00
  gripper2base_m_rad: [0.69243107, 0.051130503, 0.465996063, 0.338165349, 0.574545722, -0.442809406]
- name: s01
  gripper2base_m_rad: [0.656143526, 0.103422288, 0.438560646, 0.716082232, 0.693884569, -0.615902817]
- name: s02
  gripper2base_m_rad: [0.654221698, 0.102524635, 0.452032946, 0.590802974, 1.742646747, -0.791626128]
- name: s03
  gripper2base_m_rad: [0.69875338, -0.04301108, 0.454515137, -0.596986923, 1.80267362, 0.181355984]
- name: s04
  gripper2base_m_rad: [0.649710314, -0.098148923, 0.45251141, -0.904251412, 1.565168959, 0.500454508]
- name: s05
  gripper2base_m_rad: [0.652080411, -0.098697238, 0.434739975, -0.827517377, 0.527940976, 0.246610076]
- name: s06
  gripper2base_m_rad: [0.674912377, -0.080719599, 0.447607452, -2.075044319, -0.974176754, -1.661557126]
- name: s07
  gripper2base_m_rad: [0.642125524, -0.110073632, 0.426534389, -1.81001955, -1.4019238, -1.82180976]
- name: s08
  gripper2base_m_rad: [0.678370162, -0.080926308, 0.44684418, -0.708545831, -0.937168333, -2.718510535]
- name: s09
  gripper2base_m_rad: [0.676520935, 0.071485622, 0.444679342, 0.79869477, -0.693259375, 2.383437123]
- name: s10
  gripper2base_m_rad: [0.633461115, 0.100470759, 0.43564663, 0.940586551, -0.7121012, 2.024419511]
- name: s11
  gripper2base_m_rad: [0.670808007, 0.073969109, 0.447602587, 2.102195584, -0.508567288, 1.45554814]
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
