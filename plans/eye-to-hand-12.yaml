schema_version: 3
setup: eye-to-hand
device: arm
stations:
- name: s00
  target2cam_m_rad: [0.100835935, 0.013525909, 0.299468363, 1.047950582, 0.181022783, 1.313393876]
- name: s01
  target2cam_m_rad: [0.086799695, 0.005154018, 0.322902863, 0.347735967, 1.052077482, 1.257335126]
- name: s02
  target2cam_m_rad: [0.025115488, -0.017601016, 0.251087816, -0.300669833, 0.77110851, 1.475640588]
- name: s03
  target2cam_m_rad: [-0.084171667, -0.020838959, 0.288659925, -0.961588818, -0.078125192, 1.269364204]
- name: s04
  target2cam_m_rad: [-0.088718725, -0.000755727, 0.30569, -0.259600692, -1.081760654, 1.336698675]
- name: s05
  target2cam_m_rad: [-0.072635655, 0.030429233, 0.265744748, 0.13505932, -0.871906425, 1.680087658]
- name: s06
  target2cam_m_rad: [0.066771027, 0.023872376, 0.269176812, 0.112248593, 0.907734772, -1.611254557]
- name: s07
  target2cam_m_rad: [-0.091539142, 0.01467399, 0.291222043, 1.024120086, -0.104242246, -1.342245255]
- name: s08
  target2cam_m_rad: [-0.083552486, -0.023236731, 0.277468304, -0.009379011, -0.978239161, -1.637209773]
- name: s09
  target2cam_m_rad: [0.079355081, -0.014355835, 0.284950256, -0.99830965, 0.056201813, -1.367159815]
- name: s10
  target2cam_m_rad: [0.149717952, -0.043460161, 0.782624982, -0.235303293, 0.360048518, -1.344986164]
- name: s11
  target2cam_m_rad: [-0.007131536, 0.129610056, 0.787371476, -0.296934598, -0.521021237, -1.546417793]
pairs:
- [0, 6]
- [0, 11]
- [1, 7]
- [1, 8]
- [1, 9]
- [1, 10]
- [1, 11]
- [2, 7]
- [2, 9]
- [3, 6]
- [3, 8]
- [4, 7]
- [4, 9]
- [4, 10]
- [5, 7]
- [5, 8]
- [5, 9]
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
  bound_rotation_rad: 0.00020816505696433398
  bound_translation_m: 0.0001732808911521559
  start_ring_bound_rotation_rad: 0.00031417997982229534
  start_ring_bound_translation_m: 0.00023944708900207494
  verdict: unique
  message: 'unique: motions 0->6 and 8->9 rotate about axes 89.8 deg apart'
  axis_separation_rad: 1.5677283998542024
  optimiser: {iterations: 100, message: Iteration limit reached, objective_start: 1.560439681527055e-07, objective: 7.335895817944972e-08}
  monte_carlo: {trials: 100, method: ml, failed: 0, seed: 0, rms_rotation_rad: 0.00020357785604616663, rms_translation_m: 0.0001663415683100709}
travel: {time_s: 28.64784966901133, translation_m: 1.6031309480972002, rotation_rad: 12.139722260445227, unordered_time_s: 63.87649196840431}
