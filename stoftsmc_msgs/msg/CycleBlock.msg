# stoftsmc compact block, schema_version 3: the fields tick, t, q, v, q_ref, v_ref, a_ref, tau, current, flags, d_true, q_true, q_motor, wake_late_ns, compute_ns, latency_ns of count ticks,
# per column bit-pattern differences of order 0-2, zigzag, byte-shuffled (see stoftsmc log/block.py)
int64 first_tick
uint32 count
uint8[] data
