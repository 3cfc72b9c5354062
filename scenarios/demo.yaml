# What plain `i2snake teleop` runs when there is no display: the three modes in turn.
scenario:
  name: demo
  description: global positioning, teleoperated insertion, then an elbow move in the null space
  scene: ent
  master: demo_master.csv
  wrench: demo_wrench.csv
  duration: 7.8
  start: {insertion: -0.42}
  teleop: {scale: 0.5}
