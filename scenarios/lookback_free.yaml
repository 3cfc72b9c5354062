# A retroflexed look back. The oesophagus (2.5 cm) and the oral cavity (5 × 3.5 cm) are far too
# narrow for a 16 mm snake to turn 120°, so this runs in free space: insert 4 cm, then turn the
# hand 120° about the monitor's x axis while holding it still — the tip turns back through the
# dual-step IK (snake + virtual insertion), keeping its position, with the RCM held.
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
    tip_tracking_error_max: 0.005     # [m]
    rcm_error_max: 0.001              # [m]
    no_limit_violations: true
