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
