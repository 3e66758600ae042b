# The seed's plain body: every member a white oriented cylinder.
name: cylinders
background: [0.05, 0.05, 0.05]
ground: true
default_mesh: cylinder
