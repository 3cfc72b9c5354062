# Benchmarks of the control algorithms: `i2snake bench ik | nullspace | admittance | rates`.
#
# The operating-room geometry (arm base, RCM at the mouth, home pose) is NOT repeated here: it
# is the `placement:` section of the scene named by `scene` (scenes/ent.yaml), read through
# i2snake.config.placement.load_placement. Trajectories are given relative to the RCM frame
# (origin at the mouth entry, z = insertion direction, y = anterior) and start at the home
# pose: arm at placement.arm_home, snake straight, snake base 3 cm outside the mouth.
scene: ent

ik:
  samples: [100, 6000]          # each trajectory divided into this many samples (Fig. 6e–h)
  duration: 10.0                # [s] per trajectory: dt = duration / samples bounds joint speeds
  # A line with a normal insertion (Fig. 6a–b): the tip advances 6 cm along the insertion
  # direction while shifting 12 mm left and 8 mm down, orientation held (the snake S-bends).
  line:
    displacement: [0.012, -0.008, 0.06]   # [m] in the RCM frame
    rotation: [0.0, 0.0, 0.0]             # [rad] rotation vector over the line, RCM frame
  # A screw while retroflexing (Fig. 6c–d): the snake base advances along the insertion axis
  # while the bending plane turns about it and the tip axis bends back from 0 to `bend`
  # (each section takes a third); the tip circles the axis on a widening, advancing spiral.
  screw:
    advance: 0.05               # [m] snake base insertion over the screw
    turns: 0.5                  # turns of the bending plane about the insertion axis
    bend: 2.1                   # [rad] final angle of the tip axis from the insertion axis (120°)
  # Near the joint limits (the JLM comparison: run with dual_step and dual_step_plain_dls only):
  # the same kind of screw, but each section bends to its own final angle, the distal one to
  # 1.38 rad, 0.9° from its 80° limit; the tip axis turns up to 166°.  The redundancy lets the IK
  # share the bend out; the JLM keeps the sections off their limits, plain DLS runs into them.
  near_limit:
    advance: 0.03               # [m]
    turns: 0.5
    section_bend: [1.2, 1.3, 1.38]   # [rad] final bend of the proximal, middle, distal section
  dual_step:
    virtual_joints: [insertion] # the paper: the prismatic virtual joint only (8 DOF with the snake)
    arm_iterations: 4
    # Δx = the constant twist taking the current pose to the desired one in unit time (log6)
    virtual: {mu0: 1.0e-4, lambda_max: 0.05, error: twist}
    arm: {mu0: 1.0e-3, lambda_max: 0.05, error: twist}
    jlm: {power: 4.0, h_min: 0.001}
    # [m] the metric of step (i)'s least-norm solve: L metres of insertion cost as much as 1 rad
    # of a snake coordinate. 1.0 is the paper's plain J† (1 m ≡ 1 rad); a smaller L bends the
    # snake more and inserts less. virtual.mu0 is judged in this metric: scale it with L to
    # keep the damping where it was (`i2snake bench ik --help`)
    insertion_length: 1.0
  baselines:
    dls: {mu0: 1.0e-5, lambda_max: 0.05, error: twist}   # the same Δx for the tip task

nullspace:                      # Figs. 8b–d: the handle force drives joint 3 (Eq. 16)
  dt: 0.001                     # [s] the iiwa link period
  gain: 0.3                     # k of Eq. 16 [rad/(s·N)]; the paper gives none: 0.3 moves the
                                #   elbow its Fig. 8 tens of cm under this 4 N profile (teleop's
                                #   default, teleop.nullspace_gain, is a gentler 0.05)
  joint: lbr_iiwa_joint_3
  corrections: 1                # extra task-only iterations per period
  # force along T_fm (the direction the elbow moves), piecewise linear: [t s, F N]
  profile: [[0.0, 0.0], [0.5, 4.0], [6.0, 4.0], [6.5, 0.0], [7.0, 0.0]]

admittance:                     # Fig. 8a: a force along one handle axis, the paper's parameters
  axis: 0                       # 0 = x, 1 = y, 2 = z
  # [t s, F N], piecewise linear; 0.09 N < f_c first (no motion), then a 1 N push, then release
  profile: [[0.0, 0.0], [0.1, 0.09], [0.5, 0.09], [0.5, 1.0], [1.2, 1.0], [1.2, 0.0], [1.8, 0.0]]

rates:
  iterations: 20000             # timed calls per measurement (best of `repeats`)
  repeats: 3
