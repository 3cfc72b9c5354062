# Insertion with snake bending, through the default ENT transmission (backlash + compliance),
# compensated by the tendon calibration `i2snake calibrate tendons --backend sim --scene ent`
# (the file beside this one).  Free space (phantom off): contact would mix the wall's forces
# into the comparison with scenarios/insertion_uncalibrated.yaml (the same run without it).
scenario:
  name: insertion_calibrated
  description: >-
    Insert 30 mm, then sweep the tip ±15 mm right/left and up/down (the snake bends and
    reverses, so backlash shows), with the calibrated inverse deadband and gain in the motor
    commands.
  scene: ent
  master: insertion_calibrated_master.csv
  duration: 10.0
  ideal_transmission: false
  phantom: false
  calibration: calibrations/insertion_calibrated.yaml
  criteria:
    # measured 2.24 mm max / 1.87 mm mean (without the calibration: 8.36 / 4.51 mm)
    tip_tracking_error_max: 0.004
