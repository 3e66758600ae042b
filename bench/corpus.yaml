# The accuracy corpus (`python -m bench.corpus build`, `make bench-accuracy`): real motion capture
# (DeepMimic clips from pybullet_data, seen by a camera, actor yawed 0-40 degrees) drawn by the fake
# camera over real photographs (scikit-image's) with marker-coloured things still and moving, room light,
# motion blur, webcam noise, and written as real compressed video. Regenerated from these seeds; never
# committed as video. `fabrics: seed` clips wear shades the built-in `seed` filters take; `shop` clips
# wear what a shop sells under each colour's name and need calibrated filters.
defaults: {preset: hard, codec: mjpg, quality: 80}
clips:
  - {name: walk_cat,        motion: "mocap:walk@30",           background: photo:chelsea,         seed: 1, fabrics: seed}
  - {name: run_astronaut,   motion: "mocap:run@25",            background: photo:astronaut,       seed: 2, fabrics: seed}
  - {name: jump_garage,     motion: "mocap:jump@0",            background: photo:motorcycle_left, seed: 3, fabrics: seed}
  - {name: dance_a_coffee,  motion: "mocap:dance_a@40",        background: photo:coffee,          seed: 4, fabrics: seed, codec: mp4v}
  - {name: dance_b_rocket,  motion: "mocap:dance_b@20",        background: photo:rocket,          seed: 5, fabrics: seed}
  - {name: kick_cat,        motion: "mocap:kick@35",           background: photo:chelsea,         seed: 6, fabrics: seed}
  - {name: punch_garage,    motion: "mocap:punch@10",          background: photo:motorcycle_right,seed: 7, fabrics: seed, quality: 60}
  - {name: spin_astronaut,  motion: "mocap:spin@0",            background: photo:astronaut,       seed: 8, fabrics: seed}
  - {name: getup_up_coffee, motion: "mocap:getup_faceup@25",   background: photo:coffee,          seed: 9, fabrics: seed}
  - {name: getup_down_rocket, motion: "mocap:getup_facedown@40", background: photo:rocket,        seed: 10, fabrics: seed}
  - {name: walk_shop,       motion: "mocap:walk@0",            background: photo:astronaut,       seed: 11, fabrics: shop}
  - {name: run_shop,        motion: "mocap:run@40",            background: photo:coffee,          seed: 12, fabrics: shop}
  - {name: jump_shop,       motion: "mocap:jump@30",           background: photo:chelsea,         seed: 13, fabrics: shop, codec: mp4v}
  - {name: dance_a_shop,    motion: "mocap:dance_a@0",         background: photo:motorcycle_left, seed: 14, fabrics: shop}
  - {name: dance_b_shop,    motion: "mocap:dance_b@35",        background: photo:chelsea,         seed: 15, fabrics: shop}
  - {name: kick_shop,       motion: "mocap:kick@0",            background: photo:rocket,          seed: 16, fabrics: shop}
  - {name: punch_shop,      motion: "mocap:punch@40",          background: photo:astronaut,       seed: 17, fabrics: shop}
  - {name: spinkick_shop,   motion: "mocap:spinkick@20",       background: photo:coffee,          seed: 18, fabrics: shop}
  - {name: spin_shop,       motion: "mocap:spin@30",           background: photo:motorcycle_right,seed: 19, fabrics: shop}
  - {name: getup_up_shop,   motion: "mocap:getup_faceup@0",    background: photo:astronaut,       seed: 20, fabrics: shop}
  - {name: getup_down_shop, motion: "mocap:getup_facedown@20", background: photo:chelsea,         seed: 21, fabrics: shop}
  - {name: spinkick_cat,    motion: "mocap:spinkick@0",        background: photo:chelsea,         seed: 22, fabrics: seed}
  - {name: walk_night,      motion: "mocap:walk@40",           background: photo:hubble_deep_field, seed: 23, fabrics: seed}
  - {name: jump_night_shop, motion: "mocap:jump@40",           background: photo:hubble_deep_field, seed: 24, fabrics: shop}
  - {name: cartwheel_coffee, motion: "mocap:cartwheel@0",      background: photo:coffee,          seed: 25, fabrics: seed}
  - {name: backflip_rocket, motion: "mocap:backflip@20",       background: photo:rocket,          seed: 26, fabrics: seed}
  - {name: roll_garage,     motion: "mocap:roll@30",           background: photo:motorcycle_left, seed: 27, fabrics: shop}
  - {name: crawl_astronaut, motion: "mocap:crawl@20",          background: photo:astronaut,       seed: 28, fabrics: seed}
  - {name: dance_b_cat,     motion: "mocap:dance_b@0",         background: photo:chelsea,         seed: 29, fabrics: seed}
  - {name: spin_coffee_shop, motion: "mocap:spin@40",          background: photo:coffee,          seed: 30, fabrics: shop}
  - {name: getup_up_garage, motion: "mocap:getup_faceup@40",   background: photo:motorcycle_right, seed: 31, fabrics: seed}
  - {name: dance_a_night,   motion: "mocap:dance_a@25",        background: photo:hubble_deep_field, seed: 32, fabrics: shop}
  - {name: punch_cat,       motion: "mocap:punch@25",          background: photo:chelsea,         seed: 33, fabrics: seed}
  - {name: kick_garage_shop, motion: "mocap:kick@20",          background: photo:motorcycle_left, seed: 34, fabrics: shop}
  - {name: run_rocket,      motion: "mocap:run@0",             background: photo:rocket,          seed: 35, fabrics: seed}
  - {name: walk_coffee_shop, motion: "mocap:walk@20",          background: photo:coffee,          seed: 36, fabrics: shop}
  - {name: spin_rocket,     motion: "mocap:spin@20",           background: photo:rocket,          seed: 37, fabrics: seed}
  - {name: spin_cat_shop,   motion: "mocap:spin@10",           background: photo:chelsea,         seed: 38, fabrics: shop}
  - {name: dance_b_garage,  motion: "mocap:dance_b@40",        background: photo:motorcycle_left, seed: 39, fabrics: seed}
  - {name: dance_b_shop2,   motion: "mocap:dance_b@10",        background: photo:astronaut,       seed: 40, fabrics: shop}
  - {name: getup_down_cat,  motion: "mocap:getup_facedown@0",  background: photo:chelsea,         seed: 41, fabrics: seed}
  - {name: getup_up_rocket_shop, motion: "mocap:getup_faceup@30", background: photo:rocket,       seed: 42, fabrics: shop}
