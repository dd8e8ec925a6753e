schema_version: 2
setup: eye-in-hand
device: pan-tilt
stations:
- name: s00
  gripper2base_m_rad: [0.050185927, -0.018086382, 0.093902553, -1.485183239, 2.11392855, -0.836207049]
  joints_rad: [-0.345898607, 0.81743288]
- name: s01
  gripper2base_m_rad: [0.043811851, -0.018429544, 0.110804528, -1.266684856, 1.907024982, -1.150116946]
  joints_rad: [-0.398182113, 0.485412289]
- name: s02
  gripper2base_m_rad: [0.044172987, -0.01588022, 0.111861977, -1.296909682, 1.844410627, -1.140700198]
  joints_rad: [-0.345113503, 0.46302649]
- name: s03
  gripper2base_m_rad: [0.044425649, 0.001416426, 0.115811612, -1.500022355, 1.452959258, -0.987798207]
  joints_rad: [0.031872269, 0.376644538]
- name: s04
  gripper2base_m_rad: [0.044303996, 0.0115487, 0.1137886, -1.657092167, 1.280512157, -0.829211508]
  joints_rad: [0.254995051, 0.421476929]
- name: s05
  gripper2base_m_rad: [0.043514048, 0.017848548, 0.111701254, -1.759696395, 1.180185577, -0.727113822]
  joints_rad: [0.389250444, 0.466447098]
- name: s06
  gripper2base_m_rad: [0.050944231, 0.015584167, 0.094317673, -1.98263262, 1.466824435, -0.586846808]
  joints_rad: [0.296866682, 0.809646012]
- name: s07
  gripper2base_m_rad: [0.049974046, 0.018494288, 0.094249651, -2.018767002, 1.405474247, -0.561261322]
  joints_rad: [0.354448401, 0.8109227]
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
  bound_rotation_rad: 0.0011699306710474977
  bound_translation_m: 0.0007746862408979801
  start_ring_bound_rotation_rad: 0.001540918695831912
  start_ring_bound_translation_m: 0.0010175484891656922
  verdict: unique
  message: 'unique: motions 0->1 and 1->2 rotate about axes 85.6 deg apart'
  axis_separation_rad: 1.4932525089820956
  optimiser: {iterations: 21, message: Optimization terminated successfully, objective_start: 3.409835354967703e-06, objective: 1.9688765468942916e-06}
  monte_carlo: {trials: 100, method: ml, failed: 0, seed: 0, rms_rotation_rad: 0.0011084629488429074, rms_translation_m: 0.0007767013085733664}
  cannot_determine: ['the tilt joint''s zero offset (and any error of the plate''s mounting) is a constant factor on the plate
      side of every pose: it cannot be told apart from cam2gripper and goes into it; the pan joint''s goes into target2base',
    'two joints cannot roll the camera about its optical axis or change its distance to the target: the views are fixed by
      the mounting, so the plan can only choose pan/tilt combinations', 'motions of one joint alone are coaxial (all about
      the pan axis, or all about one tilt axis): only stations that change both joints give screw axes that are neither parallel
      nor coaxial']
travel: {time_s: 3.8005844525363397, translation_m: 0.07771917910131158, rotation_rad: 1.5623451512568574, unordered_time_s: 5.075050912410701}
