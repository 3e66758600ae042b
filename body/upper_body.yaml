# The seed's own tests: torso, head and arms only (legs off camera or unmarked).
name: upper_body
position: [320, 400]
stature: 510                  # standing height: no legs here to measure it (full_body's 360 x 170/120)
members:
  torso:           {length: 170, width: 96, angle: 0, colour: green}
  head:            {father: torso, fixation: 170, length: 70, width: 60, angle: 0}
  upper_arm_left:  {father: torso, fixation: 155, offset: 44, length: 100, width: 30, angle: -160, colour: red}
  forearm_left:    {father: upper_arm_left, fixation: 100, length: 92, width: 26, angle: -8, colour: blue}
  upper_arm_right: {father: torso, fixation: 155, offset: -44, length: 100, width: 30, angle: 160, colour: blue}
  forearm_right:   {father: upper_arm_right, fixation: 100, length: 92, width: 26, angle: 8, colour: red}
