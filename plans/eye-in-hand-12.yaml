schema_version: 3
setup: eye-in-hand
device: arm
stations:
- name: s00
  cam2target_m_rad: [-0.148728744, 0.352444023, -0.386567539, 0.847203622, 0.058261069, 1.178668093]
- name: s01
  cam2target_m_rad: [-0.145124432, 0.232512911, -0.276965212, 0.669371962, 0.206053413, 1.305945216]
- name: s02
  cam2target_m_rad: [-0.181326595, 0.01461965, -0.183826974, 0.701919294, 0.376277783, 1.438863463]
- name: s03
  cam2target_m_rad: [0.181810205, 0.083624294, -0.202222415, -0.053823168, -0.947688535, 1.610801464]
- name: s04
  cam2target_m_rad: [0.173894903, -0.082632409, -0.194539539, -0.943401656, -0.080195896, 1.491951667]
- name: s05
  cam2target_m_rad: [-0.065277297, -0.408864154, -0.418398852, -0.538507104, 0.734719923, 0.929663596]
- name: s06
  cam2target_m_rad: [-0.056224845, -0.168110419, -0.179116841, -0.708488211, 0.276113612, -0.058535608]
- name: s07
  cam2target_m_rad: [0.157023413, -0.192736785, -0.251189084, -0.368111587, -1.027956406, -1.133510813]
- name: s08
  cam2target_m_rad: [0.174595899, -0.138107011, -0.224955664, -0.172127543, -1.081377788, -1.566034653]
- name: s09
  cam2target_m_rad: [0.145634387, 0.157775606, -0.216939793, 0.873254973, 0.15482176, -1.096557401]
- name: s10
  cam2target_m_rad: [-0.174466421, 0.0659851, -0.188486985, -0.153248492, 0.874358829, -1.498776872]
- name: s11
  cam2target_m_rad: [-0.170339064, -0.075598725, -0.561681388, -0.381591795, 0.026213504, -2.02812733]
pairs:
- [0, 8]
- [0, 10]
- [0, 11]
- [1, 8]
- [1, 10]
- [2, 7]
- [2, 9]
- [2, 10]
- [3, 5]
- [3, 6]
- [3, 8]
- [3, 9]
- [4, 7]
- [4, 8]
- [4, 9]
- [4, 10]
- [5, 8]
- [5, 11]
- [6, 8]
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
  bound_rotation_rad: 0.0001462239641238334
  bound_translation_m: 8.853941404371651e-05
  start_ring_bound_rotation_rad: 0.00028833251236613734
  start_ring_bound_translation_m: 0.0009321586575896982
  verdict: unique
  message: 'unique: motions 1->7 and 2->7 rotate about axes 89.9 deg apart'
  axis_separation_rad: 1.5696482278374553
  optimiser: {iterations: 100, message: Iteration limit reached, objective_start: 9.520554006067968e-07, objective: 2.9220675523292786e-08}
  monte_carlo: {trials: 100, method: ml, failed: 0, seed: 0, rms_rotation_rad: 0.0002310950247199941, rms_translation_m: 0.00017502299123928167}
  arm_parameters_of: ur5e
travel: {time_s: 34.54483030223756, translation_m: 3.3636271774506907, rotation_rad: 10.791244850410934, unordered_time_s: 57.492749742971164}
