# The default character: a gingerbread figure made by our own code (nodes/render/character.py).
name: gingy
background: [0.08, 0.09, 0.12]
ground: true
default_mesh: "builtin:gingy"
