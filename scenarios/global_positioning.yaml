# Global positioning to the mouth: the global pedal held, a hand pushes the handle with 1.5 N
# along the insertion axis (and rolls it with 0.2 N·m) for 0.55 s; the admittance (m = 0.5 kg,
# f = 8 kg/s, f_c = 0.1 N) brings the snake tip from 8 cm outside the mouth to the mouth entry.
scenario:
  name: global_positioning
  description: hands-on admittance moves the platform to the mouth
  scene: ent
  master: global_master.csv
  wrench: global_wrench.csv
  duration: 2.2
  start: {insertion: -0.45}
  criteria:
    arm_travel_min: 0.08              # [m]
    reach_target: {name: mouth, tolerance: 0.03}
    contact_force_max: 2.0
    no_limit_violations: true
