# The default ENT scene: a supine patient, the iiwa on a pedestal at the head end, the snake
# held at the mouth. World frame: z up, x from the head towards the feet, y to the patient's left.
placement:
  arm_base:
    xyz: [-0.80, 0.0, 0.25]     # iiwa on a 0.25 m pedestal, 0.7 m behind the mouth
  rcm:
    point: [-0.10, 0.0, 0.92]   # mouth entry: 17 cm above a 0.75 m table (supine head)
    # insertion 40° below horizontal towards the feet: the oral–pharyngeal axis of an
    # extended head (transoral approach)
    normal: [0.766044443118978, 0.0, -0.6427876096865393]
    up: [0.0, 0.0, 1.0]         # anterior = up in the image
  # iiwa joints holding the snake base 3 cm outside the mouth, aligned with the RCM frame
  arm_home: [-0.4184184218224702, 0.16804099530458366, 0.5218411158119625, -1.1533287448118137,
             -0.15539345955793266, 0.9710720051090463, 1.657343376982301]
  snake_home: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  insertion_home: -0.03

# ---- the simulator scene (i2snake.config.scene) -------------------------------------------
# Everything below is read by the simulator only; `placement:` above is the one source of the
# operating-room geometry and is not repeated here.
kind: simulator
description: >-
  Supine patient on an operating table, the iiwa 14 beside the head, the i²Snake held at the
  mouth with two instruments in their channels; a mouth–oesophagus phantom along the
  insertion axis (head extended as for rigid oesophagoscopy).
seed: 0
platform: ""                  # the shipped assets/config/platform.yaml

physics:
  rate: 1000.0                # [Hz] 1 kHz: the iiwa link rate; never lower
  solver_iterations: 10       # contacts and the arm motors only (the snake has its own servo)
  gravity: [0.0, 0.0, -9.81]
  contact_erp: 0.2
  friction: 0.3               # wet mucosa on steel is slippery [chosen]
  contact_distance: 0.01      # [m] contacts tracked within 1 cm: 0.1 mm penetration in the wall-push test (Bullet's 2 cm: 0.3 mm)
  snake_inertia_scale: 30.0   # the snake links' rotational inertia ×30 (masses unchanged): at ×1 a section pressed into the wall blows up
  instrument_inertia_scale: 30.0   # the same for the instruments' links
  proximity_reach: 0.001      # [m] colliders farther from the wall skip its contact tests (0: never skip)

floor: {enabled: true, size: 6.0}
table:
  enabled: true
  top_height: 0.75            # [m] typical operating-table top height, 0.7–0.9 m adjustable
  size: [2.0, 0.55, 0.08]     # [m] length, width, top thickness
  head_end_x: -0.05           # the head rests on the table's head end, extended over it
head:
  enabled: true
  semi_axes: [0.10, 0.075, 0.09]   # [m] adult head ≈ 20 × 15 × 18 cm (length, breadth, height)
  centre: [-0.03, 0.0, 0.0]        # [m] from the mouth entry, world axes
  rgba: [0.93, 0.76, 0.65, 0.35]   # translucent, so the phantom stays visible

# Lumen dimensions of an adult, mouth gag in place and oesophagus insufflated. Lengths are along
# the centre line from the incisors (the RCM point). Sources:
#  [G]  Gray's Anatomy, 41st ed. (Standring, 2016): pharynx ≈ 12–14 cm from the skull base to
#       C6; oropharynx from the soft palate to the tip of the epiglottis; laryngopharynx
#       (hypopharynx) from the tip of the epiglottis to the lower border of the cricoid (C6);
#       oesophagus ≈ 25 cm, ≈ 2 cm wide at rest, wider when distended.
#  [E]  Endoscopy landmarks: upper oesophageal sphincter ≈ 15 cm and gastro-oesophageal
#       junction ≈ 40 cm from the incisors.
#  [A]  Airway management: incisors to the posterior pharyngeal wall ≈ 8–9 cm; maximal mouth
#       opening (inter-incisal) 4–5 cm; adult inter-molar width ≈ 5 cm.
phantom:
  enabled: true
  oral_cavity: {length: 0.080, width: 0.050, height: 0.035}   # [A] 8 cm deep, 5 cm wide, gag 3.5 cm
  oropharynx:  {length: 0.040, width: 0.035, height: 0.024}   # [G] C2–C3; [chosen] 3.5 × 2.4 cm lumen
  hypopharynx: {length: 0.030, width: 0.030, height: 0.022}   # [G] to C6 → UES at 15 cm [E]
  oesophagus:  {length: 0.250, width: 0.025, height: 0.025}   # [G] 25 cm; 2.5 cm insufflated; ends at 40 cm [E]
  # With the head extended the oral and pharyngeal axes line up (this is what makes rigid
  # oesophagoscopy possible), so the default phantom is straight: the straight snake at its
  # home pose lies on the lumen axis. Bend and curvature are parameters for other scenes.
  pharynx_bend: 0.0           # [rad]
  oesophagus_curvature: 0.0   # [1/m]
  segments_around: 24
  ring_spacing: 0.008         # [m] visual mesh (coarser renders faster)
  collision_segments_around: 16   # coarser collision mesh: contacts cost less
  collision_ring_spacing: 0.08    # [m] longest ring gap where the lumen is straight (denser at section changes and bends)
  rgba: [0.86, 0.50, 0.48, 1.0]
  obstacles:                  # a polyp on the posterior wall, 3 cm ahead of the tip at home
    - {s: 0.37, angle: -1.5707963267948966, radius: 0.004}
  targets:
    - {name: lesion, s: 0.36, angle: 1.5707963267948966, radius: 0.002}

transmission:
  # True parameters of the simulated transmission (ground truth: controllers never read them).
  ground_truth_backlash: [0.0002, 0.0003, 0.0003, 0.0003, 0.0003, 0.0003, 0.0003]   # [m]
  ground_truth_elongation: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]                     # [m]
  ground_truth_compliance: [0.0, 2.0e-6, 2.0e-6, 2.0e-6, 2.0e-6, 2.0e-6, 2.0e-6]   # [m/N]
  tension_filter: 0.005       # [s]
  joint_max_torque: 1.0       # [N·m] per half joint: holds the snake's own weight with margin
  roll_max_torque: 2.0        # [N·m]
  joint_damping: 0.02         # [N·m·s/rad] joint + tendon friction, also while a motor is saturated: without it a section pressed into the wall never settles
  motor_torque_constant: 0.0036   # [N·m/A] capstan torque per ampere [chosen]
  instrument_max_torque: 0.05     # [N·m]
  instrument_damping: 0.002       # [N·m·s/rad] the same, for each instrument joint

camera:
  fps: 15.0                   # [Hz] tip camera stream
  render_scale: 0.4           # render 256×192, upsample to 640×480 (TinyRenderer: ~90 ms at full size)
  light:
    reference_distance: 0.02  # [m] full brightness at 2 cm, ∝ 1/d² beyond
    ambient: 0.04
    gain: 1.0
  overview:
    eye: [0.55, -1.3, 1.45]
    target: [-0.40, 0.0, 0.85]
    fov_y: 0.7853981633974483
    width: 640
    height: 480

devices:
  snake: {backend: sim, command_rate: 100.0}
  instruments: {backend: sim, command_rate: 100.0}
  arm: {backend: sim, command_rate: 1000.0}
  force_sensor: {backend: sim, rate: 8000.0, noise: 0.0, script: []}
  master: {backend: sim, rate: 100.0, script: [], replay: ""}
  pedals: {backend: sim, script: []}
  camera: {backend: sim}
