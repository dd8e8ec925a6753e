schema_version: 2
setup: eye-in-hand
device: pan-tilt
stations:
- name: s00
  gripper2base_m_rad: [0.050185884, -0.018086486, 0.093902585, -1.485180966, 2.113930029, -0.836208373]
  joints_rad: [-0.345900705, 0.817432275]
- name: s01
  gripper2base_m_rad: [0.043811753, -0.018429168, 0.110804962, -1.266685291, 1.907012199, -1.15012111]
  joints_rad: [-0.398175617, 0.485403158]
- name: s02
  gripper2base_m_rad: [0.044173044, -0.015879795, 0.111862135, -1.296914792, 1.844400401, -1.140698168]
  joints_rad: [-0.345104578, 0.463023121]
- name: s03
  gripper2base_m_rad: [0.044425848, 0.00142347, 0.115811001, -1.500125634, 1.452829236, -0.987695217]
  joints_rad: [0.03203053, 0.376658277]
- name: s04
  gripper2base_m_rad: [0.04430693, 0.011512431, 0.113798609, -1.656517008, 1.281103572, -0.829793267]
  joints_rad: [0.254212226, 0.421258302]
- name: s05
  gripper2base_m_rad: [0.043514839, 0.017842628, 0.111703921, -1.759591483, 1.180271906, -0.727213181]
  joints_rad: [0.389127605, 0.466390386]
- name: s06
  gripper2base_m_rad: [0.050944982, 0.015581685, 0.094317721, -1.982601545, 1.466876119, -0.586868251]
  joints_rad: [0.296818, 0.809645113]
- name: s07
  gripper2base_m_rad: [0.049975085, 0.018491886, 0.09424884, -2.0187497, 1.405535698, -0.561273459]
  joints_rad: [0.35439936, 0.81093792]
pairs:
- [0, 1]
- [0, 3]
- [0, 4]
- [0, 5]
- [1, 5]
- [1, 6]
- [1, 7]
- [2, 5]
- [2, 7]
- [3, 7]
- [4, 7]
- [5, 6]
- [5, 7]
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
  hand_eye_m_rad: [0.01, -0.03, 0.025, 0.01, -0.015, 0.02]
  fixed_m_rad: [0.55, 0.0, -0.2, -1.552008, 1.552008, -0.943777]
  distance_m: 0.4
  cell: hecal.cell/world.yaml
constraints:
  margin_px: 20.0
  min_distance_m: 0.25
  max_distance_m: 0.8
  min_view_angle_rad: 0.0
  max_view_angle_rad: 1.3089969389957472
  min_separation_rad: 0.05235987755982989
  min_spacing_m: 0.0
  floor_clearance_m: 0.0
  pan_limits_rad: [-2.8, 2.8]
  tilt_limits_rad: [-0.5, 1.2]
predicted:
  noise: {robot_rotation_rad: 0.0005, robot_translation_m: 0.0005, camera_rotation_rad: 0.0005, camera_translation_m: 5.0e-05,
    camera_noise_reference_distance_m: 0.4}
  translation_weight_rad2_per_m2: 1.0
  bound_rotation_rad: 0.0011699279715969085
  bound_translation_m: 0.0007746894227437371
  start_ring_bound_rotation_rad: 0.001540918695831912
  start_ring_bound_translation_m: 0.0010175484891656922
  verdict: unique
  message: 'unique: motions 0->1 and 1->2 rotate about axes 85.6 deg apart'
  axis_separation_rad: 1.493763253820033
  optimiser: {iterations: 21, message: Optimization terminated successfully, objective_start: 3.409835354967703e-06, objective: 1.968875160435881e-06}
  monte_carlo: {trials: 100, method: ml, failed: 0, seed: 0, rms_rotation_rad: 0.0011084295067078196, rms_translation_m: 0.000776671315850871}
  cannot_determine: ['the tilt joint''s zero offset (and any error of the plate''s mounting) is a constant factor on the plate
      side of every pose: it cannot be told apart from cam2gripper and goes into it; the pan joint''s goes into target2base',
    'two joints cannot roll the camera about its optical axis or change its distance to the target: the views are fixed by
      the mounting, so the plan can only choose pan/tilt combinations', 'motions of one joint alone are coaxial (all about
      the pan axis, or all about one tilt axis): only stations that change both joints give screw axes that are neither parallel
      nor coaxial']
travel: {time_s: 3.8004210672932994, translation_m: 0.07771435147760171, rotation_rad: 1.5622377494158224, unordered_time_s: 5.073161399510543}
