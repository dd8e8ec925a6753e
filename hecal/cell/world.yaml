# The default simulated cell of hecal (hecal.fakes.cell.load_world()).
#
# Units are in the key names: metres (_m), radians (_rad), seconds (_s), hertz (_hz), pixels (_px,
# and the camera's width, height, fx, fy, cx, cy). Poses are [x, y, z, rx, ry, rz] (metres, then a
# rotation vector in radians, as a UR controller writes them) or a row-major 4x4 matrix; each is
# named src2dst and maps points from frame src into frame dst. Noise sigmas are, as in hecal.geometry.noise
# (Tsai & Lenz 1989, Sec. IV-A), the RMS of the magnitude of the 3-D error vector unless a key
# says "per joint".
#
# A world file of your own may give only the keys that differ from this one: every other key
# keeps the value below (the target, when given, is taken whole).
schema_version: 1
name: default cell (UR-class arm, 1280x800 camera, ChArUco 8x6 30 mm)
setup: eye-in-hand            # eye-in-hand | eye-to-hand (the sim:// option setup= overrides it)

eye_in_hand:
  # Camera on a bracket on the flange: 55 mm off the axis, 45 mm ahead of the flange, turned
  # 90 degrees about the tool axis and tilted by a few degrees.
  cam2gripper: [0.055, -0.020, 0.045, 0.054967, 0.007854, 1.569840]
  # The target lies printed side up on the table, its centre 0.35 m in front of the base.
  target2base: [0.350, 0.020, 0.000, 3.093610, 0.546977, 0.000000]

eye_to_hand:
  # A fixed camera 0.95 m in front of the base, 0.55 m up, looking back at the robot 20 degrees down.
  cam2base: [0.950, 0.000, 0.550, -1.461515, -1.461515, 1.023364]
  # The target plate on the flange, printed side facing along the tool axis, 15 mm ahead of it.
  target2gripper: [0.004, -0.003, 0.015, 3.125898, 0.313636, 0.000000]

target:
  type: charuco
  columns: 8
  rows: 6
  square_size_m: 0.030
  marker_size_m: 0.022
  dictionary: DICT_5X5_100
  origin: center
  margin_m: 0.010

camera:
  # A global-shutter 1280x800 module with a ~70 degree horizontal field of view and a mild
  # barrel distortion; the board spans about half the image width at 0.4 m.
  width: 1280
  height: 800
  fx: 905.0
  fy: 904.2
  cx: 641.3
  cy: 397.8
  dist: [-0.09, 0.06, 0.0003, -0.0002, -0.01]   # OpenCV order k1 k2 p1 p2 k3
  noise_sigma: 1.5          # read noise, grey levels RMS
  blur_sigma_px: 0.7        # lens point spread, output pixels
  exposure: 0.9             # gain on the scene radiance (1: white paper at grey level 255)
  vignetting: 0.25          # strength of the cos^4 falloff, 0..1
  background: 95            # grey level of the scene behind the target
  frame_rate_hz: 30.0       # frames are exposed at k / frame_rate_hz seconds of simulated time
  supersample: 2            # rays per pixel side in the renderer

robot:
  # A UR5e, flange pose in its base frame.
  kinematics: ur5e          # stations must have a UR5e joint solution (hecal.cell.ur_kinematics)
  reach_min_m: 0.20         # the flange closer to the base origin than this hits the base column
  reach_max_m: 0.85
  workspace_min_m: [-0.85, -0.85, -0.10]
  workspace_max_m: [0.85, 0.85, 1.00]
  floor_z_m: 0.05           # the table top plus clearance: the flange stays above it
  max_flange_elevation_rad: 1.05   # the tool z axis may point at most this far above the horizontal
  repeatability_m: 3.0e-5   # a new error each move
  repeatability_rad: 5.0e-5
  accuracy_m: 5.0e-4        # systematic: the kinematic error's RMS flange error (joint zeros, DH lengths, twists)
  accuracy_rad: 5.0e-4
  encoder_noise_m: 2.0e-6   # a new error each read
  encoder_noise_rad: 5.0e-6
  speed_m_s: 0.10           # default move speed (the sim:// option speed= overrides it)
  start_gripper2base: null  # where the arm stands at the start, [x, y, z, rx, ry, rz] (m, rad); null: the
                            # flange pose from which the camera sees the board head-on from 0.42 m

settle:
  # The reported pose trails the flange (first-order lag); the flange rings after every stop.
  lag_time_constant_s: 0.04
  ring_amplitude_m: 2.0e-4
  ring_amplitude_rad: 4.0e-4
  ring_frequency_hz: 6.0
  ring_decay_s: 0.12

pan_tilt:
  # A two-axis pan-tilt unit (sim://?kind=ptu): pan about the base z axis, then tilt about the
  # rotated y axis (positive tilt looks down). At pan = tilt = 0 the mounting plate's frame (the
  # "gripper") has z forward along the base x axis, x to the right (-y), y down (-z).
  tilt_axis_offset_m: [0.0, 0.0, 0.085]   # the tilt axis from the base origin, in the panned frame
  flange_offset_m: [0.030, 0.0, 0.045]    # the plate origin from the tilt axis, in the tilted frame
  pan_limits_rad: [-2.8, 2.8]
  tilt_limits_rad: [-0.5, 1.2]
  speed_rad_s: 0.4
  repeatability_rad: 1.0e-4   # per joint, a new error each move
  accuracy_rad: 1.0e-3        # per joint: the zero offset of each axis
  encoder_noise_rad: 2.0e-5   # per joint, a new error each read
  eye_in_hand:
    cam2gripper: [0.010, -0.030, 0.025, 0.010, -0.015, 0.020]
    target2base: [0.550, 0.000, -0.200, -1.552008, 1.552008, -0.943777]
  eye_to_hand:
    cam2base: [0.550, 0.050, 0.200, -1.268325, -1.382199, 1.218113]
    target2gripper: [0.000, 0.000, 0.020, 3.137666, 0.157014, 0.000000]
