"""Names, order and indices of the observation vector; free of Gymnasium, for controllers too.

Controllers index observations with the constants below (``obs[REF_WHEEL_ANGLE]``),
never with bare numbers; the env exposes the names as
``env.unwrapped.observation_names``.
"""

OBSERVATION_NAMES: tuple[str, ...] = (
    "pitch_rad",
    "wheel_angle_rad",
    "pitch_rate_radps",
    "wheel_rate_radps",
    "ref_wheel_angle_rad",
    "ref_wheel_rate_radps",
    "ref_wheel_accel_radps2",
    "tracking_error_m",
    "tracking_error_rate_mps",
)
N_STATE = 4  # the sensors: [psi, theta_w, psi_dot, theta_w_dot], the linear model's state
# Indices of the entries that code reads: the sensors, then the reference (nothing reads
# the tracking error and its rate by index).
PITCH, WHEEL_ANGLE, PITCH_RATE, WHEEL_RATE = range(N_STATE)
REF_WHEEL_ANGLE, REF_WHEEL_RATE, REF_WHEEL_ACCEL = range(N_STATE, N_STATE + 3)
SENSOR_NAMES: tuple[str, ...] = OBSERVATION_NAMES[:N_STATE]
