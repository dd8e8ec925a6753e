"""The solvers' names, the arm-error modes and models, and the verification's default counts, as
plain values: what the command line offers and defaults to, importable without numpy or OpenCV.

:mod:`hecal.calibration.solvers` re-exports :data:`METHODS`; its ``OPENCV_METHODS`` maps
:data:`OPENCV_METHOD_NAMES` to OpenCV's flags, in this order.
"""

#: OpenCV's ``calibrateHandEye`` methods, for comparison (Tsai, Park, Horaud, Andreff, Daniilidis).
OPENCV_METHOD_NAMES = ("opencv-tsai", "park", "horaud", "andreff", "daniilidis")
#: Every solver :func:`hecal.calibrate` takes: ml refines the best closed form.
METHODS = ("ml", "tsai", "chen", *OPENCV_METHOD_NAMES)

#: Estimation modes of ``hecal solve --arm-error``: off, on, or on when held-out prediction says so.
ARM_ERROR_MODES = ("none", "joint-offsets", "auto")
#: The UR arm models ``--arm-model`` names: the keys of :data:`hecal.cell.ur_kinematics.ARM_MODELS` (a test
#: holds them equal), here without the kinematics and their numpy.
ARM_MODEL_NAMES = ("ur3e", "ur5e", "ur10e", "ur16e")

#: The default number of k-fold folds (:mod:`hecal.calibration.verify`).
DEFAULT_FOLDS = 5
#: The default number of bootstrap resamples (:mod:`hecal.calibration.uncertainty`): the bootstrap
#: checks the covariance against a factor of 2 (``BOOTSTRAP_RATIO``), and 60 resamples give its
#: 1 sigma to about 9 % (200 took 0.5 s of every solve for 5 %).
BOOTSTRAP_RESAMPLES = 60
