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
(
    PITCH,
    WHEEL_ANGLE,
    PITCH_RATE,
    WHEEL_RATE,
    REF_WHEEL_ANGLE,
    REF_WHEEL_RATE,
    REF_WHEEL_ACCEL,
    TRACKING_ERROR,
    TRACKING_ERROR_RATE,
) = range(len(OBSERVATION_NAMES))
N_STATE = 4  # the sensors: [psi, theta_w, psi_dot, theta_w_dot], the linear model's state
SENSOR_NAMES: tuple[str, ...] = OBSERVATION_NAMES[:N_STATE]
