# sead_msgs/msg/AxisTelemetry: one sample of one axis of sead's loop, its telemetry line re-encoded by
# sead-bridge (docs/ros2.md). Published on sead/<instance>/<axis>/telemetry.
builtin_interfaces/Time stamp   # when the bridge received the sample (wall clock)
string axis                     # the axis' name ([[axis]] name; "sea" with one axis)
uint32 axis_index               # its index in sead's configuration
uint64 cycle                    # sead's loop cycle: t_s = cycle x 1 ms; consecutive at decimation 1
float64 t_s
float64 ref_n                   # force reference (N)
float64 force_n                 # measured spring force (N)
float64 cmd_nm                  # motor torque command (Nm)
float64 d_hat                   # disturbance estimate
float64 alpha_hat               # control-gain estimate
float64 force_rate_hat          # the running law's force-rate estimate F_hat' (N/s)
string state                    # disabled | enabled | fault
string fault                    # the fault's name; empty when none
string mode                     # tracking | zero-force | impedance
float64 wake_latency_us
float64 compute_us
