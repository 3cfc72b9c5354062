# Insertion into the oesophagus under teleoperation (the ent scene, phantom on, the default
# transmission with its backlash and compliance). The teleop pedal is held while the hand moves
# 0.30 m towards the monitor; at scale 0.5 the tip goes 15 cm deeper, from the oral cavity past
# the upper oesophageal sphincter (15 cm from the incisors).
scenario:
  name: insertion_oesophagus
  description: teleoperated insertion from the oral cavity into the upper oesophagus
  scene: ent
  master: insertion_oesophagus_master.csv
  duration: 7.2
  start: {insertion: -0.33}      # snake base 33 cm before the mouth: tip 3.6 cm inside
  teleop: {scale: 0.5}
  criteria:
    tip_tracking_error_max: 0.005     # [m] with backlash (the ideal-transmission target is 0.5 mm)
    rcm_error_max: 0.001              # [m]
    contact_force_max: 2.0            # [N]
    arm_travel_min: 0.14              # [m] the platform really inserted 14 cm or more
    no_limit_violations: true
