# i²Snake platform configuration. SI units throughout: m, rad, s, N, kg.
#
# Numbers marked [paper] are from Berthet-Rayne et al., "The i²Snake Robotic Platform for
# Endoscopic Surgery", Ann. Biomed. Eng. 46(10):1663-1675, 2018. The paper gives no vertebra
# geometry; numbers marked [chosen] are plausible values, with the reasoning beside them, and
# every one can be changed here.

snake:
  vertebrae: 13                 # [paper] 13 vertebrae, 12 rolling joints, 3 sections of 2 DOF
  outer_diameter: 0.016         # [paper] 16 mm
  # Straight length = base_length + 11·pitch + 2·rolling_radius + tip_length
  #                 = 0.026 + 0.308 + 0.010 + 0.022 = 0.366 m  [paper: 36.6 cm]
  base_length: 0.026            # [chosen] roll-joint housing to the 1st rolling centre
  vertebra_pitch: 0.028         # [chosen] 12 vertebrae of 28 mm make up the paper's 36.6 cm
  rolling_radius: 0.005         # [chosen] 5 mm: a rolling surface inside the 8 mm outer radius
                                #   that still leaves room for the channels and tendon holes
  tip_length: 0.022             # [chosen] camera/LED head beyond the last rolling centre
  roll_limits: [-1.5707963267948966, 1.5707963267948966]   # [chosen] ±90°: two tendons on a
                                #   pulley wrap at most a quarter turn each way
  # A section angle is the total bend of the section in one plane: its two coupled rolling
  # joints turn half of it each. ±80° per section allows 3 × 80° = 240° of bend in one plane,
  # i.e. full retroflexion (≥ 180°) with margin [paper: "can fully retro-flex and form S-shapes"].
  section_limits: [-1.3962634015954636, 1.3962634015954636]
  roll_velocity_limit: 1.5      # [chosen] rad/s (86°/s): EC 13 + gearhead through a capstan
  section_velocity_limit: 1.5   # [chosen] rad/s
  vertebra_mass: 0.010          # [chosen] 10 g of 3D-printed stainless steel per vertebra
  tendons:
    # 8 tendons per section [paper], split [chosen] (the paper says only that same-plane
    # rolling joints are "coupled mechanically" and that the 26 are driven by 7 motors): an
    # antagonistic actuation pair per plane (4, on the outer circle, on the capstans) and 4
    # passive coupling tendons (inner circle, on no motor) that tie the two same-plane rolling
    # joints of the section together; plus 2 on the base-roll pulley: 26 tendons [paper].
    actuation_radius: 0.0072    # [chosen] outside the channels (which reach 6 mm)
    coupling_radius: 0.0064     # [chosen]
    hole_depth: 0.005           # [chosen] = rolling_radius: holes on the rolling-centre line,
                                #   so each antagonistic pair keeps its total length and the
                                #   capstan neither slackens nor over-tensions it
                                #   (research/algorithms.md §2.2). Any other value is modelled.
    # Each section's tendons are turned by this angle about the snake axis so that the 12
    # actuation tendons passing the proximal vertebrae do not share holes [chosen: -12°, 0°, 12°].
    section_angle_offsets: [-0.20943951023931953, 0.0, 0.20943951023931953]
    capstan_radius: 0.004       # [chosen] 4 mm capstans on the 7 EC 13 motors [paper: 7 motors]
    roll_pulley_radius: 0.008   # [chosen] base-roll pulley: 2:1 reduction from its capstan
  # Four 4.0 mm channels [paper]: camera with light, two instruments, suction/irrigation.
  # Instruments left and right of the axis, the camera above them: the instruments come in
  # from the lower left and lower right of the image, as on a clinical endoscope.
  channels:
    - {name: camera, use: camera, angle: 1.5707963267948966, radius: 0.004, diameter: 0.004}
    - {name: instrument_left, use: instrument, angle: 0.0, radius: 0.004, diameter: 0.004}
    - {name: instrument_right, use: instrument, angle: 3.141592653589793, radius: 0.004, diameter: 0.004}
    - {name: suction, use: suction, angle: -1.5707963267948966, radius: 0.004, diameter: 0.004}
  camera:
    width: 640                  # [paper] 640×480
    height: 480
    fov_y: 1.2217304763960306   # [chosen] 70° vertical: typical of 3 mm endoscope modules
    near: 0.001                 # [chosen] 1 mm
    far: 0.15                   # [chosen] 150 mm

instrument:
  count: 2                      # [paper] two robotic instruments
  diameter: 0.0038              # [paper] 3.8 mm
  hinges: 5                     # [paper] 5 DOF of alternating orthogonal hinges, plus a grasper
  hinge_spacing: 0.004          # [chosen] links about as long as they are wide (Fig. 3b)
  hinge_limits: [-0.7853981633974483, 0.7853981633974483]   # [chosen] ±45° per hinge
  jaw_length: 0.006             # [chosen] 6 mm grasper jaws
  grasper_limits: [0.0, 1.0471975511965976]                  # [chosen] 0–60° opening
  deployed_length: 0.010        # [chosen] 10 mm of flexible shaft out of the channel
  max_deployed_length: 0.040    # [chosen]
  velocity_limit: 3.0           # [chosen] rad/s per hinge

arm:
  model: KUKA LBR iiwa 14 R820
  urdf: ""                      # empty: the vendored assets/iiwa14/model.urdf (pybullet_data)
  # KUKA's joint limits ±170, ±120, ±170, ±120, ±170, ±120, ±175° (in rad)
  joint_limits:
    - [-2.9670597283903604, 2.9670597283903604]
    - [-2.0943951023931953, 2.0943951023931953]
    - [-2.9670597283903604, 2.9670597283903604]
    - [-2.0943951023931953, 2.0943951023931953]
    - [-2.9670597283903604, 2.9670597283903604]
    - [-2.0943951023931953, 2.0943951023931953]
    - [-3.0543261909900767, 3.0543261909900767]
  # KUKA's velocity limits 85, 85, 100, 75, 130, 135, 135 °/s (in rad/s)
  velocity_limits: [1.4835298641951802, 1.4835298641951802, 1.7453292519943295,
                    1.3089969389957472, 2.2689280275926285, 2.356194490192345, 2.356194490192345]
  torque_limits: [320.0, 320.0, 176.0, 176.0, 110.0, 40.0, 40.0]   # KUKA data sheet, N·m
  # external torque per joint at which the controller stops the arm (Sunrise's collision
  # detection, set in the robot's safety configuration) [N·m; chosen: a hand on the handle
  # gives a few N·m, the snake or an instrument jammed against the head hundreds]; null: none
  collision_torque: [30.0, 30.0, 30.0, 30.0, 30.0, 30.0, 30.0]
  flange:                       # flange relative to lbr_iiwa_link_7 (A7 is 126 mm from the
    xyz: [0.0, 0.0, 0.045]      #   wrist centre; link_7's frame sits 81 mm from it)

mount:
  ft_sensor:                    # sensing frame of the ATI Mini40 relative to the flange
    xyz: [0.0, 0.0, 0.0122]     # [ATI] Mini40: 40 mm diameter, 12.2 mm thick
  ft_sensor_size: [0.040, 0.0122]
  handle:                       # centre of the grip relative to the sensing frame
    xyz: [0.0, 0.0, 0.060]      # [chosen]
  handle_size: [0.035, 0.120]   # [chosen] diameter, length
  snake_base:                   # snake base (roll axis origin) relative to the handle centre:
    xyz: [0.0, 0.0, 0.100]      #   past the motor unit that carries the 7 EC 13 motors [chosen]
  payload:                      # what hangs on the F/T sensor (the paper: the handle alone): the
    mass: 0.0                   #   weight its readings carry [kg]; the paper gives no masses:
    com: [0.0, 0.0, 0.0]        #   identify yours with `i2snake calibrate payload` [unknown]
