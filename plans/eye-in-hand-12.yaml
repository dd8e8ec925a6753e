schema_version: 3
setup: eye-in-hand
device: arm
stations:
- name: s00
  cam2target_m_rad: [-0.1728508, 0.039269601, -0.179121391, 0.571193871, 0.510887397, 1.506168702]
- name: s01
  cam2target_m_rad: [-0.172275647, 0.097566769, -0.200069455, 0.986314135, 0.015741877, 1.490928861]
- name: s02
  cam2target_m_rad: [0.1264607, 0.199920879, -0.239049902, 0.420960982, -1.024961831, 1.261451817]
- name: s03
  cam2target_m_rad: [0.171039036, 0.113924608, -0.207669518, 0.061740514, -1.017954488, 1.407576717]
- name: s04
  cam2target_m_rad: [0.170519715, -0.116372617, -0.208618038, -1.035964896, 0.076155329, 1.487589452]
- name: s05
  cam2target_m_rad: [-0.059016249, -0.239037568, -0.248797084, -0.649625654, 0.870518646, 1.097574445]
- name: s06
  cam2target_m_rad: [-0.16001618, 0.155848232, -0.225720358, 0.248353049, 1.082073862, -1.344862916]
- name: s07
  cam2target_m_rad: [-0.171117643, -0.110329347, -0.205742306, -1.019220717, -0.046066754, -1.488978297]
- name: s08
  cam2target_m_rad: [-0.158508889, -0.159352574, -0.227127765, -1.107048172, -0.268827629, -1.494694966]
- name: s09
  cam2target_m_rad: [0.156267026, -0.162537033, -0.22784561, -0.273027702, -1.082422792, -1.330588765]
- name: s10
  cam2target_m_rad: [0.173060577, 0.066153349, -0.187223032, 0.885443058, -0.162050003, -1.498538791]
- name: s11
  cam2target_m_rad: [0.157974233, 0.160237104, -0.227383367, 1.11189391, 0.271276764, -1.507276839]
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
