# sead_msgs/msg/Mode: a mode request on sead/<instance>/<axis>/mode (accept_setpoints = true only).
string mode                     # tracking | zero-force | impedance
float64 stiffness_nm_per_deg    # impedance only; 0 = sead's default (0.035)
