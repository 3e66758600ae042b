# The seed's ten-member body with DESIGN.md's default marker layout.
# Units are pixels of a 640x480 frame; angles are relative to the father (degrees,
# 0 = aligned, positive counter-clockwise in the image). Left/right are the actor's own.
name: full_body
position: [320, 272]          # the hips (root joint)
members:
  torso:           {length: 120, width: 66, angle: 0, colour: green}
  head:            {father: torso, fixation: 120, length: 52, width: 44, angle: 0}
  upper_arm_left:  {father: torso, fixation: 110, offset: 30, length: 72, width: 22, angle: -160, colour: red}
  forearm_left:    {father: upper_arm_left, fixation: 72, length: 66, width: 19, angle: -8, colour: blue}
  upper_arm_right: {father: torso, fixation: 110, offset: -30, length: 72, width: 22, angle: 160, colour: blue}
  forearm_right:   {father: upper_arm_right, fixation: 72, length: 66, width: 19, angle: 8, colour: red}
  thigh_left:      {father: torso, fixation: 0, offset: 17, length: 96, width: 30, angle: -174, colour: yellow}
  shin_left:       {father: thigh_left, fixation: 96, length: 92, width: 25, angle: 2, colour: pink}
  thigh_right:     {father: torso, fixation: 0, offset: -17, length: 96, width: 30, angle: 174, colour: pink}
  shin_right:      {father: thigh_right, fixation: 96, length: 92, width: 25, angle: -2, colour: yellow}
