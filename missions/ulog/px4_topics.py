"""The PX4 topics dscquad logs, with PX4's field names and types (PX4-Autopilot ``msg/*.msg``).

Each topic is written in the ``.msg`` notation (``float32[4] q``), without
the constants and comments, and turned into a :class:`missions.ulog.encoder.Topic`.
Flight Review, PlotJuggler and pyulog find their fields by these names.
The versions: VehicleAttitude, VehicleLocalPosition, VehicleStatus, BatteryStatus and
EstimatorStatus as in PX4 v1.15; VehicleAttitudeSetpoint with the ``roll_body``/``pitch_body``/
``yaw_body`` fields of v1.14 (older Flight Review versions plot them; newer ones use ``q_d``).

How often each is logged (:data:`INTERVAL_MS`) follows PX4's logger, default profile
(``src/modules/logger/logged_topics.cpp``: ``add_topic(name, interval_ms)``; 0: every sample).
"""

from __future__ import annotations

from missions.ulog.encoder import Topic

_MSG_TYPES = {
    "uint64": "uint64_t",
    "int64": "int64_t",
    "uint32": "uint32_t",
    "int32": "int32_t",
    "uint16": "uint16_t",
    "int16": "int16_t",
    "uint8": "uint8_t",
    "int8": "int8_t",
    "float32": "float",
    "float64": "double",
    "bool": "bool",
    "char": "char",
}


def msg_topic(name: str, text: str) -> Topic:
    """A topic from ``.msg`` field lines (``type name`` or ``type[n] name``).

    >>> msg_topic("t", "uint64 timestamp\\nfloat32[3] v").format
    't:uint64_t timestamp;float[3] v;'
    """
    fields = []
    for line in text.strip().splitlines():
        kind, field = line.split()
        count = 1
        if kind.endswith("]"):
            kind, n = kind[:-1].split("[")
            count = int(n)
        fields.append((_MSG_TYPES[kind], field, count))
    return Topic(name, tuple(fields))


_ATTITUDE = """
uint64 timestamp
uint64 timestamp_sample
float32[4] q
float32[4] delta_q_reset
uint8 quat_reset_counter
"""
_LOCAL_POSITION = """
uint64 timestamp
uint64 timestamp_sample
bool xy_valid
bool z_valid
bool v_xy_valid
bool v_z_valid
float32 x
float32 y
float32 z
float32[2] delta_xy
uint8 xy_reset_counter
float32 delta_z
uint8 z_reset_counter
float32 vx
float32 vy
float32 vz
float32 z_deriv
float32[2] delta_vxy
uint8 vxy_reset_counter
float32 delta_vz
uint8 vz_reset_counter
float32 ax
float32 ay
float32 az
float32 heading
float32 heading_var
float32 unaided_heading
float32 delta_heading
uint8 heading_reset_counter
bool heading_good_for_control
float32 tilt_var
bool xy_global
bool z_global
uint64 ref_timestamp
float64 ref_lat
float64 ref_lon
float32 ref_alt
float32 dist_bottom
float32 dist_bottom_var
bool dist_bottom_valid
uint8 dist_bottom_sensor_bitfield
float32 eph
float32 epv
float32 evh
float32 evv
bool dead_reckoning
float32 vxy_max
float32 vz_max
float32 hagl_min
float32 hagl_max
"""

VEHICLE_ATTITUDE = msg_topic("vehicle_attitude", _ATTITUDE)
VEHICLE_ATTITUDE_GROUNDTRUTH = msg_topic("vehicle_attitude_groundtruth", _ATTITUDE)
VEHICLE_LOCAL_POSITION = msg_topic("vehicle_local_position", _LOCAL_POSITION)
VEHICLE_LOCAL_POSITION_GROUNDTRUTH = msg_topic("vehicle_local_position_groundtruth", _LOCAL_POSITION)
VEHICLE_ATTITUDE_SETPOINT = msg_topic(
    "vehicle_attitude_setpoint",
    """
uint64 timestamp
float32 roll_body
float32 pitch_body
float32 yaw_body
float32 yaw_sp_move_rate
float32[4] q_d
float32[3] thrust_body
bool reset_integral
bool fw_control_yaw_wheel
""",
)
VEHICLE_LOCAL_POSITION_SETPOINT = msg_topic(
    "vehicle_local_position_setpoint",
    """
uint64 timestamp
float32 x
float32 y
float32 z
float32 yaw
float32 yawspeed
float32 vx
float32 vy
float32 vz
float32[3] acceleration
float32[3] jerk
float32[3] thrust
""",
)
VEHICLE_RATES_SETPOINT = msg_topic(
    "vehicle_rates_setpoint",
    """
uint64 timestamp
float32 roll
float32 pitch
float32 yaw
float32[3] thrust_body
bool reset_integral
""",
)
ACTUATOR_OUTPUTS = msg_topic(
    "actuator_outputs",
    """
uint64 timestamp
uint32 noutputs
float32[16] output
""",
)
SENSOR_COMBINED = msg_topic(
    "sensor_combined",
    """
uint64 timestamp
float32[3] gyro_rad
uint32 gyro_integral_dt
int32 accelerometer_timestamp_relative
float32[3] accelerometer_m_s2
uint32 accelerometer_integral_dt
uint8 accelerometer_clipping
uint8 gyro_clipping
uint8 accel_calibration_count
uint8 gyro_calibration_count
""",
)
VEHICLE_STATUS = msg_topic(
    "vehicle_status",
    """
uint64 timestamp
uint64 armed_time
uint64 takeoff_time
uint8 arming_state
uint8 latest_arming_reason
uint8 latest_disarming_reason
uint64 nav_state_timestamp
uint8 nav_state_user_intention
uint8 nav_state
uint8 executor_in_charge
uint32 valid_nav_states_mask
uint32 can_set_nav_states_mask
uint16 failure_detector_status
uint8 hil_state
uint8 vehicle_type
bool failsafe
bool failsafe_and_user_took_over
uint8 failsafe_defer_state
bool emergency_declared
bool gcs_connection_lost
uint8 gcs_connection_lost_counter
bool high_latency_data_link_lost
bool is_vtol
bool is_vtol_tailsitter
bool in_transition_mode
bool in_transition_to_fw
uint8 system_type
uint8 system_id
uint8 component_id
bool safety_button_available
bool safety_off
bool power_input_valid
bool usb_connected
bool open_drone_id_system_present
bool open_drone_id_system_healthy
bool parachute_system_present
bool parachute_system_healthy
bool avoidance_system_required
bool avoidance_system_valid
bool rc_calibration_in_progress
bool calibration_enabled
bool pre_flight_checks_pass
""",
)
BATTERY_STATUS = msg_topic(
    "battery_status",
    """
uint64 timestamp
bool connected
float32 voltage_v
float32 voltage_filtered_v
float32 current_a
float32 current_filtered_a
float32 current_average_a
float32 discharged_mah
float32 remaining
float32 scale
float32 time_remaining_s
float32 temperature
uint8 cell_count
uint8 source
uint8 priority
uint16 capacity
uint16 cycle_count
uint16 average_time_to_empty
uint16 serial_number
uint16 manufacture_date
uint16 state_of_health
uint16 max_error
uint8 id
uint16 interface_error
float32[14] voltage_cell_v
float32 max_cell_voltage_delta
bool is_powering_off
bool is_required
uint16 faults
uint32 custom_faults
uint8 warning
uint8 mode
""",
)
ESTIMATOR_STATUS = msg_topic(
    "estimator_status",
    """
uint64 timestamp
uint64 timestamp_sample
float32[3] output_tracking_error
uint16 gps_check_fail_flags
uint64 control_mode_flags
uint32 filter_fault_flags
float32 pos_horiz_accuracy
float32 pos_vert_accuracy
float32 hdg_test_ratio
float32 vel_test_ratio
float32 pos_test_ratio
float32 hgt_test_ratio
float32 tas_test_ratio
float32 hagl_test_ratio
float32 beta_test_ratio
uint16 solution_status_flags
uint8 reset_count_vel_ne
uint8 reset_count_vel_d
uint8 reset_count_pos_ne
uint8 reset_count_pod_d
uint8 reset_count_quat
float32 time_slip
bool pre_flt_fail_innov_heading
bool pre_flt_fail_innov_height
bool pre_flt_fail_innov_pos_horiz
bool pre_flt_fail_innov_vel_horiz
bool pre_flt_fail_innov_vel_vert
bool pre_flt_fail_mag_field_disturbed
uint32 accel_device_id
uint32 gyro_device_id
uint32 baro_device_id
uint32 mag_device_id
uint8 health_flags
uint8 timeout_flags
float32 mag_inclination_deg
float32 mag_inclination_ref_deg
float32 mag_strength_gs
float32 mag_strength_ref_gs
""",
)

#: The logging interval of each topic (ms; 0: every sample), PX4's default logger profile.  PX4 logs
#: vehicle_status and sensor_combined on every update; the ground truth as PX4 SITL does.
INTERVAL_MS = {
    VEHICLE_ATTITUDE.name: 50,
    VEHICLE_ATTITUDE_SETPOINT.name: 50,
    VEHICLE_LOCAL_POSITION.name: 100,
    VEHICLE_LOCAL_POSITION_SETPOINT.name: 100,
    VEHICLE_RATES_SETPOINT.name: 20,
    ACTUATOR_OUTPUTS.name: 100,
    SENSOR_COMBINED.name: 0,
    BATTERY_STATUS.name: 200,
    ESTIMATOR_STATUS.name: 200,
    VEHICLE_ATTITUDE_GROUNDTRUTH.name: 10,
    VEHICLE_LOCAL_POSITION_GROUNDTRUTH.name: 20,
}
#: vehicle_status: on every change, and at least this often (commander publishes it at 2 Hz).
STATUS_INTERVAL_MS = 500

#: PX4's vehicle_status.nav_state values dscquad's modes map to.
NAV_STATE = {  # vehicle_status.msg's NAVIGATION_STATE_*, one for every dscquad.vehicle_types.FlightMode
    "Altitude": 1,
    "Position": 2,
    "Mission": 3,
    "Hold": 4,
    "Return": 5,
    "Offboard": 14,
    "Stabilized": 15,
    "Takeoff": 17,
    "Land": 18,
}
ARMING_STATE_DISARMED, ARMING_STATE_ARMED = 1, 2
VEHICLE_TYPE_ROTARY_WING = 1
MAV_TYPE_QUADROTOR = 2
