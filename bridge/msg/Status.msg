# sead_msgs/msg/Status: sead's status (its control socket's `status` reply) and the bridge's own, on
# sead/<instance>/status and from its queryable (docs/ros2.md).
builtin_interfaces/Time stamp   # when the bridge received it (wall clock)
string state                    # axis 0's (sead's top-level fields)
string fault
string mode
float64 time_s
uint64 cycles
uint64 overruns
string lease_state              # none | held | expired
string lease_reason             # timeout | disconnected; empty otherwise
string lease_fallback           # zero-force | disable
string[] axis_names             # per axis, in configuration order
string[] axis_states
string[] axis_modes
float64[] axis_reference_n
float64[] axis_force_n
bool connected                  # the bridge's telemetry subscription is up
uint64 telemetry_received
uint64 telemetry_lost
uint32 commanders               # live commander tokens (sead/<instance>/commander/*)
uint64 commands_relayed         # network commands relayed to sead's socket
uint64 commands_refused         # refused by the bridge (no or several commanders, silence) or by sead
string status_json              # sead's whole status object, as it sent it
