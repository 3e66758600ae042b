# The seed's filter set, as its code used it (DESIGN.md). Hue 0-360 (red wraps through 0),
# S and V 0-255. Listed by descending draw value, so first match == highest draw value.
name: seed
filters:
  - {colour: blue,   draw: 200, h: [150, 200], s: [100, 255], v: [0, 255]}
  - {colour: red,    draw: 160, h: [358, 15],  s: [150, 255], v: [25, 255]}
  - {colour: pink,   draw: 120, h: [300, 357], s: [100, 255], v: [20, 200]}
  - {colour: yellow, draw: 80,  h: [20, 60],   s: [150, 255], v: [100, 255]}
  - {colour: green,  draw: 40,  h: [60, 150],  s: [150, 255], v: [80, 255]}
