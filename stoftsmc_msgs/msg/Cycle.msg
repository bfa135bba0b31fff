# stoftsmc cycle record, schema_version 3; SI units
int64 tick  # [1] tick index k since start (t = k*h); may jump when the loop skips overrun ticks
float64 t  # [s] controller time k*h
float64[6] q  # [rad] measured joint position (stale joint: what the law ran on, dead-reckoned or the STO's prediction)
float64[6] v  # [rad/s] joint velocity the law used
float64[6] q_ref  # [rad] reference position
float64[6] v_ref  # [rad/s] reference velocity
float64[6] a_ref  # [rad/s^2] reference acceleration
float64[6] e1  # [rad] position error
float64[6] e2  # [rad/s] velocity error
float64[6] s  # [rad/s] sliding variable
float64[6] z2  # [rad/s] observer velocity state at the start of the tick
float64[6] z3  # [rad/s^2] observer disturbance state at the start of the tick
float64[6] tau_cmd  # [N*m] law output before saturation
float64[6] tau  # [N*m] torque applied after saturation
float64[6] current  # [A] motor current command or measurement
int64 flags  # [bits] bit i<6: joint i saturated; FLAG_FAULT=1<<8, FLAG_STALE_FEEDBACK=1<<9, FLAG_OVERRUN=1<<10, FLAG_STOP_RAMP=1<<11; bit 16+i: joint i stale; bit 24+i: joint i rate limited
float64[6] d_true  # [rad/s^2] simulator's true lumped disturbance; NaN on a real arm
float64[6] q_true  # [rad] simulator's true link position (what e1 metrics measure); NaN on a real arm
float64[6] q_motor  # [rad] motor-side encoder position, joint side (a dual-encoder drive's 0x60E4:01); NaN where the drive reports none
int64 wake_late_ns  # [ns] how late the loop woke after its absolute deadline
int64 compute_ns  # [ns] time from wake to command sent
int64 latency_ns  # [ns] feedback age at use (0 in simulation)
