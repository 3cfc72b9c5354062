# The baseline of scenarios/insertion_calibrated.yaml: the same run without the calibration.
scenario:
  name: insertion_uncalibrated
  description: >-
    Insert 30 mm, then sweep the tip ±15 mm right/left and up/down (the snake bends and
    reverses, so backlash shows), without any compensation of the transmission in the motor
    commands (the baseline of insertion_calibrated.yaml).
  scene: ent
  master: insertion_calibrated_master.csv
  duration: 10.0
  ideal_transmission: false
  phantom: false
