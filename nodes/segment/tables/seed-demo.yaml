# The seed's later "commercial demo" set: wider S/V ranges for dimmer rooms.
name: seed-demo
filters:
  - {colour: blue,   draw: 200, h: [150, 250], s: [60, 255],  v: [0, 255]}
  - {colour: red,    draw: 160, h: [350, 5],   s: [150, 255], v: [50, 255]}
  - {colour: pink,   draw: 120, h: [300, 357], s: [50, 255],  v: [40, 200]}
  - {colour: yellow, draw: 80,  h: [20, 60],   s: [100, 255], v: [100, 255]}
  - {colour: green,  draw: 40,  h: [60, 150],  s: [100, 255], v: [80, 255]}
