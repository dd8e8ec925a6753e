schema_version: 3
setup: eye-to-hand
device: arm
stations:
- name: s00
  target2cam_m_rad: [0.101005522, 0.013728335, 0.30023044, 1.045859387, 0.185857851, 1.306568936]
- name: s01
  target2cam_m_rad: [0.090039194, 0.001424588, 0.326256872, 0.284724827, 1.061832175, 1.217464154]
- name: s02
  target2cam_m_rad: [0.058716792, -0.03562506, 0.252725247, -0.258394919, 0.743728849, 1.699260891]
- name: s03
  target2cam_m_rad: [-0.086560299, -0.021332522, 0.291358283, -0.962521367, -0.10303088, 1.244301268]
- name: s04
  target2cam_m_rad: [-0.085327445, -0.001046796, 0.306128559, -0.245547471, -1.073918475, 1.335529157]
- name: s05
  target2cam_m_rad: [-0.07424626, 0.030216017, 0.268038616, 0.147411859, -0.867717726, 1.684348421]
- name: s06
  target2cam_m_rad: [0.074145786, 0.025747138, 0.271134678, 0.067351477, 0.930769845, -1.635896811]
- name: s07
  target2cam_m_rad: [-0.092297588, 0.01419575, 0.291442551, 1.027171279, -0.111923658, -1.33694025]
- name: s08
  target2cam_m_rad: [-0.084220214, -0.022320671, 0.279225061, -0.001983398, -0.985706302, -1.623469741]
- name: s09
  target2cam_m_rad: [0.071365997, -0.010782895, 0.283019868, -1.007002468, 0.042302141, -1.426511764]
- name: s10
  target2cam_m_rad: [0.145004618, -0.031878154, 0.784126833, -0.28888859, 0.453628692, -1.26314235]
- name: s11
  target2cam_m_rad: [-0.005583348, 0.125067897, 0.788120096, -0.337758063, -0.573612682, -1.535474208]
pairs:
- [0, 6]
- [0, 8]
- [1, 7]
- [1, 8]
- [1, 9]
- [1, 11]
- [2, 7]
- [2, 9]
- [2, 10]
- [3, 6]
- [3, 8]
- [4, 7]
- [4, 9]
- [5, 7]
- [5, 8]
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
  bound_rotation_rad: 0.00020865002568311712
  bound_translation_m: 0.00017314747520279643
  start_ring_bound_rotation_rad: 0.00031417997982229534
  start_ring_bound_translation_m: 0.00023944708900207494
  verdict: unique
  message: 'unique: motions 1->7 and 0->1 rotate about axes 89.6 deg apart'
  axis_separation_rad: 1.5646592895318998
  optimiser: {iterations: 100, message: Iteration limit reached, objective_start: 1.560439681527055e-07, objective: 7.351488138666843e-08}
  monte_carlo: {trials: 100, method: ml, failed: 0, seed: 0, rms_rotation_rad: 0.00020537296703034743, rms_translation_m: 0.00016622528183221773}
travel: {time_s: 28.871966355017047, translation_m: 1.619792405595854, rotation_rad: 12.481923491491296, unordered_time_s: 64.0332064980505}
