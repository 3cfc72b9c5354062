# Collision prevention: the null-space pedal held, 4 N on the handle along the direction in
# which joint 3 moves the elbow (Eq. 16, k = 0.3 rad/(s·N)) for 6 s, the snake in the mouth;
# the elbow moves by tens of centimetres while the snake and its tip stay still.
scenario:
  name: nullspace_elbow
  description: the iiwa's elbow moves in the null space; the tip holds
  scene: ent
  master: nullspace_master.csv
  wrench: nullspace_wrench.csv
  duration: 7.2
  start: {insertion: -0.03}
  teleop: {nullspace_gain: 0.3}       # k of Eq. 16, bench nullspace's (default 0.05): Fig. 8's travel
  criteria:
    elbow_travel_min: 0.20            # [m] (paper: tens of cm)
    ee_drift_nullspace_max: 0.00001   # [m] simulated tip (paper, Fig. 8c: < 10 µm; here 0.1 µm)
    rcm_error_max: 0.001
    no_limit_violations: true
