# Teleoperation of an instrument (the ent scene, phantom on, the default transmission). The
# snake holds 3.6 cm inside the oral cavity while the master drives the left instrument: the
# teleop pedal held, the hand moves 6 mm to the right, then 6 mm up (at scale 0.5: 3 mm each at
# the instrument's tip, in the camera's frame), then opens the grip to 0.6 rad and closes it to
# 0.1 rad; the grasper follows within its limits. The instrument's IK (its 5 hinges: tip
# position and pointing axis) runs every tick; the arm and the snake hold.
# The tip misses its command by 2.4 mm on average and 2.5 mm at most, nearly all of it from the
# start: under the default transmission's backlash and compliance the snake's own tip sags
# 2.1 mm below its command, and the channel the instrument leaves from with it. With an ideal
# transmission (no sag) 0.8 mm at most, which is the IK's: the target keeps the pointing axis,
# and five hinges at a fixed deployed length reach that point with that axis only in part
# (still, at the end, the joints are at their command and their tip 0.8 mm from the target).
scenario:
  name: instrument_grasp
  description: the master drives the left instrument, then opens and closes its grasper
  scene: ent
  master: instrument_grasp_master.csv
  duration: 4.2
  start: {insertion: -0.33}      # snake base 33 cm before the mouth: tip 3.6 cm inside
  target: instrument_left
  teleop: {scale: 0.5}
  criteria:
    tip_tracking_error_max: 0.003     # [m] (a miswired hinge misses by centimetres)
    contact_force_max: 2.0            # [N]
    no_limit_violations: true
