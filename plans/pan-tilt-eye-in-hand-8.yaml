schema_version: 2
setup: eye-in-hand
device: pan-tilt
stations:
- name: s00
  gripper2base_m_rad: [0.050186009, -0.018086187, 0.093902492, -1.485187533, 2.113925758, -0.836204548]
  joints_rad: [-0.345894644, 0.817434022]
- name: s01
  gripper2base_m_rad: [0.043811776, -0.018429252, 0.110804863, -1.266685226, 1.907015089, -1.150120136]
  joints_rad: [-0.398177062, 0.485405248]
- name: s02
  gripper2base_m_rad: [0.044173031, -0.015879891, 0.111862099, -1.296913643, 1.844402699, -1.140698624]
  joints_rad: [-0.345106584, 0.463023879]
- name: s03
  gripper2base_m_rad: [0.044425381, 0.001406941, 0.115812433, -1.499883292, 1.45313434, -0.987936869]
  joints_rad: [0.031659173, 0.376626058]
- name: s04
  gripper2base_m_rad: [0.044305083, 0.011535276, 0.113792309, -1.656879241, 1.280731009, -0.829426859]
  joints_rad: [0.254705323, 0.421395921]
- name: s05
  gripper2base_m_rad: [0.043514597, 0.017844485, 0.111703075, -1.759624543, 1.180244998, -0.727181945]
  joints_rad: [0.389166083, 0.466408389]
- name: s06
  gripper2base_m_rad: [0.050945085, 0.015581342, 0.094317728, -1.982597255, 1.466883254, -0.586871211]
  joints_rad: [0.29681128, 0.809644989]
- name: s07
  gripper2base_m_rad: [0.049975228, 0.018491554, 0.09424873, -2.01874728, 1.40554416, -0.561275158]
  joints_rad: [0.354392589, 0.810939983]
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
  bound_rotation_rad: 0.0011699298369735936
  bound_translation_m: 0.000774686961886518
  start_ring_bound_rotation_rad: 0.0015409186958319112
  start_ring_bound_translation_m: 0.0010175484891656959
  verdict: unique
  message: 'unique: motions 0->1 and 1->2 rotate about axes 85.6 deg apart'
  axis_separation_rad: 1.4936677753312595
  optimiser: {iterations: 25, message: Optimization terminated successfully, objective_start: 3.409835354967708e-06, objective: 1.968875712358023e-06}
  monte_carlo: {trials: 200, method: ml, failed: 0, seed: 0, rms_rotation_rad: 0.0011413573694988148, rms_translation_m: 0.0007534820443503238}
  cannot_determine: ['the tilt joint''s zero offset (and any error of the plate''s mounting) is a constant factor on the plate
      side of every pose: it cannot be told apart from cam2gripper and goes into it; the pan joint''s goes into target2base',
    'two joints cannot roll the camera about its optical axis or change its distance to the target: the views are fixed by
      the mounting, so the plan can only choose pan/tilt combinations', 'motions of one joint alone are coaxial (all about
      the pan axis, or all about one tilt axis): only stations that change both joints give screw axes that are neither parallel
      nor coaxial']
travel: {time_s: 3.8004745706511165, translation_m: 0.07771677839723228, rotation_rad: 1.5622918557986771, unordered_time_s: 5.074324967197539}
