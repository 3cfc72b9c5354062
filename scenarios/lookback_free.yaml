# A retroflexed look back. The oesophagus (2.5 cm) and the oral cavity (5 × 3.5 cm) are far too
# narrow for a 16 mm snake to turn 120°, so this runs in free space: insert 4 cm, then the hand
# follows the arc of a retroflexion and turns 120° about the monitor's x axis; the dual-step IK
# (snake + virtual insertion) curls the snake back, with the RCM held.
# The default transmission has 0.3 mm of tendon backlash per capstan (≈ 2.4° per section) and
# compliance: a retroflexed tip then misses its command by about a centimetre — the paper's
# "main limitation"; `i2snake calibrate tendons` and the compensation reduce it. With an ideal
# transmission (tests/sim/test_teleop_runtime.py) the scaled hand moves at 6.8 cm/s, so the
# command runs at the 5 cm/s tip speed limit; the measured joints' tip stays within 0.05 mm of
# it and the RCM within 0.01 mm; the simulated tip within 1.3 mm (the sim's snake joint servo
# lags its motors by ≈ 15 ms).
scenario:
  name: lookback_free
  description: insertion, then a 120° retroflexed look back in free space
  scene: ent
  phantom: false
  master: lookback_master.csv
  duration: 9.0
  start: {insertion: -0.20}
  teleop: {scale: 0.5}
  criteria:
    tip_bend_min: 1.92                # [rad] 110°: the tip looks back
    tip_tracking_error_max: 0.015     # [m] with backlash
    rcm_error_max: 0.001              # [m]
    no_limit_violations: true
