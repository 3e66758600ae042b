# The seed's own Maya Gingy (Alias RTG 4.04), read from ../shared/seed beside the checkout.
name: seed_gingy
background: [0.0, 0.0, 0.0]
ground: false
members:
  torso:           {mesh: ../../../../shared/seed/rtg/gingy/torso.rtg, scale: [1.0, 1.0, 1.0]}
  head:            {mesh: ../../../../shared/seed/rtg/gingy/head.rtg}
  upper_arm_left:  {mesh: ../../../../shared/seed/rtg/gingy/arm.rtg}
  upper_arm_right: {mesh: ../../../../shared/seed/rtg/gingy/arm.rtg}
  forearm_left:    {mesh: ../../../../shared/seed/rtg/gingy/forearm.rtg}
  forearm_right:   {mesh: ../../../../shared/seed/rtg/gingy/forearm.rtg}
  thigh_left:      {mesh: ../../../../shared/seed/rtg/gingy/leg.rtg}
  thigh_right:     {mesh: ../../../../shared/seed/rtg/gingy/leg.rtg}
  shin_left:       {mesh: ../../../../shared/seed/rtg/gingy/shin_left.rtg}
  shin_right:      {mesh: ../../../../shared/seed/rtg/gingy/shin_right.rtg}
