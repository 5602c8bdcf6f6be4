"""The choices of the estimator's string parameters, in code order: the kernel compares the
codes (a choice's index here), config.py offers the names. Nothing else imports here."""
FILTER_TYPES = ('vqf', 'complementary', 'mahony', 'madgwick')
WORLD_FRAMES = ('enu', 'ned')
MOTION_MODELS = ('free', 'cruise', 'highpass')
MOTION_PROFILES = ('', 'rail', 'foot', 'oscillating', 'free')

VQF, COMPLEMENTARY, MAHONY, MADGWICK = (FILTER_TYPES.index(n) for n in FILTER_TYPES)
REPLAY = len(FILTER_TYPES)    # not a parameter: a given orientation (VQF's, or replay_rows')
ENU, NED = (WORLD_FRAMES.index(n) for n in WORLD_FRAMES)
FREE, CRUISE, HIGHPASS = (MOTION_MODELS.index(n) for n in MOTION_MODELS)
FOOT = MOTION_PROFILES.index('foot')
