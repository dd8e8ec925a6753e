schema_version: 2
setup: eye-in-hand
device: arm
stations:
- name: s00
  gripper2base_m_rad: [0.140814578, -0.118720704, 0.181329621, -2.827055612, -0.478332161, -0.950065044]
- name: s01
  gripper2base_m_rad: [0.168466413, -0.181107155, 0.190805311, -2.356023738, -0.375023789, -0.617175917]
- name: s02
  gripper2base_m_rad: [0.530405174, -0.19413783, 0.262366011, -2.13332383, -0.604791784, 0.70664348]
- name: s03
  gripper2base_m_rad: [0.54898036, -0.087066024, 0.252436332, -2.364536786, -0.500544297, 0.990079054]
- name: s04
  gripper2base_m_rad: [0.446896823, 0.207963474, 0.275672457, 2.201612234, 0.328144054, -0.621758169]
- name: s05
  gripper2base_m_rad: [0.152749567, 0.21516233, 0.291043027, 1.979760496, 0.708411441, 0.346641058]
- name: s06
  gripper2base_m_rad: [0.284388233, -0.208312988, 0.286885957, -0.30342635, 2.391896792, 1.306440969]
- name: s07
  gripper2base_m_rad: [0.151930078, 0.122984789, 0.251386422, -0.477278176, 2.250325797, -0.651635116]
- name: s08
  gripper2base_m_rad: [0.15030623, 0.181292762, 0.260071789, -0.52070034, 2.215848698, -0.913284179]
- name: s09
  gripper2base_m_rad: [0.49288224, 0.277764811, 0.217248241, 0.329210549, -2.501057668, 1.267700251]
- name: s10
  gripper2base_m_rad: [0.601690578, 0.048050855, 0.196395438, 0.420669589, -2.357178079, -0.470840594]
- name: s11
  gripper2base_m_rad: [0.62274172, -0.057869826, 0.244470978, 0.480055233, -2.245844475, -1.0167001]
pairs:
- [0, 7]
- [0, 10]
- [1, 6]
- [1, 9]
- [2, 8]
- [2, 11]
- [3, 7]
- [3, 10]
- [3, 11]
- [4, 6]
- [4, 9]
- [5, 7]
- [5, 8]
- [5, 9]
- [5, 10]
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
  frames: [cam2gripper, target2base]
  hand_eye_m_rad: [0.055, -0.02, 0.045, 0.054967, 0.007854, 1.56984]
  fixed_m_rad: [0.35, 0.02, 0.0, -3.093609289, -0.546976874, -0.0]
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
  bound_rotation_rad: 0.0001960669755211915
  bound_translation_m: 0.00016019352573729334
  start_ring_bound_rotation_rad: 0.00030220839431443244
  start_ring_bound_translation_m: 0.0002298376366973943
  verdict: unique
  message: 'unique: motions 0->6 and 1->2 rotate about axes 89.6 deg apart'
  axis_separation_rad: 1.5646774164800152
  optimiser: {iterations: 100, message: Iteration limit reached, objective_start: 1.441552528367509e-07, objective: 6.410422457817236e-08}
  monte_carlo: {trials: 100, method: ml, failed: 0, seed: 0, rms_rotation_rad: 0.00020079369370444548, rms_translation_m: 0.00016551297965792}
travel: {time_s: 28.577517154602727, translation_m: 2.747611895482551, rotation_rad: 11.264610963696569, unordered_time_s: 54.67620060958671}
