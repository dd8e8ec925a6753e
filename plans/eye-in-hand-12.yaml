schema_version: 2
setup: eye-in-hand
device: arm
stations:
- name: s00
  gripper2base_m_rad: [0.281697648, -0.208627859, 0.288423524, -0.311503072, 2.383802023, 1.303998033]
- name: s01
  gripper2base_m_rad: [0.215196206, -0.103185381, 0.262649798, -0.402245576, 2.367205392, 0.747750402]
- name: s02
  gripper2base_m_rad: [0.151257336, 0.18673031, 0.25996504, -0.542630446, 2.215343382, -0.929107344]
- name: s03
  gripper2base_m_rad: [0.496254562, 0.275414001, 0.216074533, 0.33717262, -2.493168551, 1.254322118]
- name: s04
  gripper2base_m_rad: [0.549937843, 0.189832021, 0.183515811, 0.410742954, -2.457077966, 0.691543971]
- name: s05
  gripper2base_m_rad: [0.622402394, -0.059052776, 0.244658242, 0.47853619, -2.247336416, -1.019348825]
- name: s06
  gripper2base_m_rad: [0.359466263, 0.280115545, 0.291932632, 2.080883496, 0.15245508, -0.301072006]
- name: s07
  gripper2base_m_rad: [0.449346737, 0.203767018, 0.274615173, 2.212043589, 0.340674066, -0.632829175]
- name: s08
  gripper2base_m_rad: [0.548772001, -0.088290471, 0.252177183, -2.361339022, -0.504931748, 0.986771491]
- name: s09
  gripper2base_m_rad: [0.244756376, -0.26614043, 0.232633151, -2.155338472, -0.340655198, -0.265639448]
- name: s10
  gripper2base_m_rad: [0.174767524, -0.191610474, 0.194730382, -2.32219712, -0.359288107, -0.577824327]
- name: s11
  gripper2base_m_rad: [0.0803263, 0.048120392, 0.22195886, 2.322807156, 0.438472374, 0.893121611]
pairs:
- [0, 6]
- [0, 7]
- [0, 9]
- [0, 10]
- [1, 7]
- [1, 10]
- [2, 8]
- [2, 11]
- [3, 6]
- [3, 7]
- [3, 9]
- [3, 10]
- [4, 7]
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
  frames: [cam2gripper, target2base]
  hand_eye_m_rad: [0.055, -0.02, 0.045, 0.054967, 0.007854, 1.56984]
  fixed_m_rad: [0.35, 0.02, 0.0, -3.093609289, -0.546976874, -0.0]
  distance_m: 0.4
  cell: hecal.fakes/world.yaml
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
predicted:
  noise: {robot_rotation_rad: 0.0005, robot_translation_m: 0.0005, camera_rotation_rad: 0.0005, camera_translation_m: 5.0e-05,
    camera_noise_reference_distance_m: 0.4}
  translation_weight_rad2_per_m2: 1.0
  bound_rotation_rad: 0.0001953115202768912
  bound_translation_m: 0.00015935365106625662
  start_ring_bound_rotation_rad: 0.0003087640677194744
  start_ring_bound_translation_m: 0.00023513084483096753
  verdict: unique
  message: 'unique: motions 2->8 and 10->11 rotate about axes 88.9 deg apart'
  axis_separation_rad: 1.5510237399581004
  optimiser: {iterations: 100, message: Iteration limit reached, objective_start: 1.506217637056007e-07, objective: 6.354017606101673e-08}
  monte_carlo: {trials: 200, method: ml, failed: 0, seed: 0, rms_rotation_rad: 0.00020296710489619175, rms_translation_m: 0.00015880606834830585}
travel: {time_s: 28.230265266807404, translation_m: 2.7367450900985655, rotation_rad: 11.502567356736368, unordered_time_s: 65.39118901565521}
