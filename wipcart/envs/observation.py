"""Names and order of the observation vector, free of Gymnasium so controllers can use them."""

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
SENSOR_NAMES: tuple[str, ...] = OBSERVATION_NAMES[:4]
