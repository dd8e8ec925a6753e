schema_version: 3
setup: eye-in-hand
device: arm
stations:
- name: s00
  cam2target_m_rad: [-0.159223568, 0.335229924, -0.37497138, 0.859868838, 0.055108325, 1.217034179]
- name: s01
  cam2target_m_rad: [-0.165927101, 0.209321603, -0.269920771, 0.734879871, 0.179729636, 1.435612783]
- name: s02
  cam2target_m_rad: [-0.175343143, 0.025982282, -0.179114991, 0.645951983, 0.383184613, 1.533963225]
- name: s03
  cam2target_m_rad: [0.183228612, 0.082393624, -0.203016183, -0.050666832, -0.940750057, 1.664695607]
- name: s04
  cam2target_m_rad: [0.172094465, -0.064665426, -0.185759148, -0.869266427, -0.163127829, 1.489794036]
- name: s05
  cam2target_m_rad: [-0.087137648, -0.430002364, -0.443307809, -0.433969091, 0.820209233, 1.154102482]
- name: s06
  cam2target_m_rad: [-0.07121571, -0.165257563, -0.181821324, -0.761166812, 0.340591582, -0.067364323]
- name: s07
  cam2target_m_rad: [0.091577422, -0.23428563, -0.25417696, -0.586311958, -0.888809003, -1.016862336]
- name: s08
  cam2target_m_rad: [0.180172019, -0.136283639, -0.228280387, -0.16400458, -1.076047783, -1.568110754]
- name: s09
  cam2target_m_rad: [0.136786527, 0.168162342, -0.218997282, 0.865224699, 0.194878372, -1.078407392]
- name: s10
  cam2target_m_rad: [-0.17204658, 0.079036718, -0.191313364, -0.096397712, 0.91588791, -1.439260472]
- name: s11
  cam2target_m_rad: [-0.168172525, -0.047714757, -0.620856515, -0.322058976, 0.0558768, -2.057007231]
pairs:
- [0, 8]
- [0, 10]
- [1, 7]
- [1, 10]
- [2, 7]
- [2, 9]
- [2, 10]
- [3, 5]
- [3, 6]
- [3, 8]
- [3, 9]
- [3, 11]
- [4, 8]
- [4, 9]
- [4, 10]
- [5, 11]
- [6, 8]
- [7, 10]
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
  bound_rotation_rad: 0.00014796715475293008
  bound_translation_m: 8.888087341657718e-05
  start_ring_bound_rotation_rad: 0.00028833251236613734
  start_ring_bound_translation_m: 0.0009321586575896982
  verdict: unique
  message: 'unique: motions 0->8 and 0->4 rotate about axes 89.6 deg apart'
  axis_separation_rad: 1.5635367531824298
  optimiser: {iterations: 100, message: Iteration limit reached, objective_start: 9.520554006067968e-07, objective: 2.979408854497118e-08}
  monte_carlo: {trials: 100, method: ml, failed: 0, seed: 0, rms_rotation_rad: 0.00023588857072365525, rms_translation_m: 0.00017686650225720544}
  arm_parameters_of: ur5e
travel: {time_s: 35.36500102538347, translation_m: 3.4701990381653447, rotation_rad: 11.030480730812425, unordered_time_s: 57.73365059836461}
