# 3-D motion from two cameras: each camera's own 2-D chain (camera.yaml, under /cam0/ and /cam1/), then the
# 3-D skeleton pairing their poses and blobs (/cam0/markers, ...) by source time, telling the blobs apart across the
# views -> /body/pose3d, motion3d.csv and a 3-D motion.bvh; the render
# node draws the character in 3-D (view:=cam0|cam1|orbit) and the 3-D skeleton over each camera's frames.
#
#   python -m launch two_cameras.yaml                          # the fake rig: two webcams 70 deg apart, 3 m
#   python -m launch two_cameras.yaml motion:=mocap:spin preset:=hard filters0:=cal0.yaml filters1:=cal1.yaml
#   python -m launch two_cameras.yaml cam0:=0 cam1:=2 cameras:=cameras.yaml realtime:=true
#   python -m launch two_cameras.yaml realtime:=true foxglove:=8766  # live in Foxglove: launch/foxglove_layout_3d.json
#   python -m launch --show-args two_cameras.yaml
#
# More cameras: include camera.yaml once more (namespace: cam2, view: cam2) and add cam2 to pose3d's and render's
# views (and to view's choices; and the foxglove node's).
# Outputs in out:=DIR (default runs/3d-<stamp>): motion3d.csv, motion.bvh (3-D rotations), motion.glb,
# render.mp4 (the character from view:=cam0|cam1|orbit), overlay_cam0.mp4 and overlay_cam1.mp4 (the 3-D skeleton
# projected into each camera), session.mcap (record:=true), summary.json (with the fake rig: the error of the
# 3-D directions against its truth).
summary: $(var out)/summary.json
launch:
  - arg: {name: cam0, default: synthetic, description: "camera cam0's source: synthetic (the fake rig) | camera | device index | video file | image folder | .mcap log"}
  - arg: {name: cam1, default: synthetic, description: "camera cam1's source (as cam0)"}
  - arg: {name: cameras, default: fake, description: "the rig's cameras.yaml (python -m cameras.calibrate cameras), or fake: the fake rig"}
  - arg: {name: out, default: "runs/3d-$(now)", type: folder, description: output folder}
  - arg: {name: realtime, default: false, type: bool, description: "true: pace at the source rate, keep only the latest frame; false: lossless, as fast as possible"}
  - arg: {name: frames, default: 0, type: int, min: 0, description: "stop after N frames (0 = whole source; the fake rig: the whole clip)"}
  - arg: {name: frames0, default: $(var frames), type: int, min: 0, description: "cam0's frames (default: frames)"}
  - arg: {name: frames1, default: $(var frames), type: int, min: 0, description: "cam1's frames (default: frames; fewer than cam0's: a camera that stops)"}
  - arg: {name: record, default: false, type: bool, description: "record every topic to session.mcap"}
  - arg: {name: evaluate, default: true, type: bool, description: "compare the 3-D pose with the fake rig's truth in summary.json"}
  - arg: {name: motion, default: "mocap:dance_a", description: "the fake rig's 3-D motion: mocap:NAME[@YAW] (DeepMimic clips: walk, dance_a, spin, punch, ...; YAW turns the actor to its own left) or a .bvh file"}
  - arg: {name: preset, default: plain, description: "the fake rig's realism in each view: plain, mild, studio, hard (calibrate the filters per camera)"}
  - arg: {name: filters, default: seed, description: "colour table for both cameras: seed, seed-demo, or a YAML file"}
  - arg: {name: filters0, default: $(var filters), description: "cam0's colour table (default: filters)"}
  - arg: {name: filters1, default: $(var filters), description: "cam1's colour table (default: filters)"}
  - arg: {name: body, default: full_body, description: "body model: full_body or a YAML file"}
  - arg: {name: render, default: true, type: bool, description: "write render.mp4, overlay_cam0.mp4, overlay_cam1.mp4 and motion.glb"}
  - arg: {name: view, default: cam0, choices: [cam0, cam1, orbit], description: "the character's virtual camera in render.mp4: cam0 (the first camera's view), cam1, or orbit (circling the actor)"}
  - arg: {name: preview, default: "off", description: "port for the live browser preview on 127.0.0.1 (cam0's overlay and the character), or off"}
  - arg: {name: foxglove, default: "off", description: "port for the live Foxglove bridge (Foxglove app: open connection ws://127.0.0.1:PORT; layout launch/foxglove_layout_3d.json), or off"}
  - arg: {name: foxglove_idle, default: true, type: bool, description: "the bridge runs only on CPU the graph leaves over (SCHED_IDLE); false: at nice 10, for a machine busy with other work, where an idle viewer gets no frames"}
  - arg: {name: height, default: 1.75, type: float, min: 0.3, max: 3.0, description: "the actor's height in metres: the scale of motion.bvh, motion.glb and the character"}
  - arg: {name: skeleton, default: members, choices: [members, mixamo], description: "joint names of motion.bvh and motion.glb: members or mixamo"}
  - include:
      file: camera.yaml
      namespace: cam0
      args: {view: cam0, source: $(var cam0), cameras: $(var cameras), realtime: $(var realtime), frames: $(var frames0),
             motion: $(var motion), preset: $(var preset), filters: $(var filters0), body: $(var body)}
  - include:
      file: camera.yaml
      namespace: cam1
      args: {view: cam1, source: $(var cam1), cameras: $(var cameras), realtime: $(var realtime), frames: $(var frames1),
             motion: $(var motion), preset: $(var preset), filters: $(var filters1), body: $(var body)}
  - node:
      name: pose3d
      scheduling: $(if $(var realtime) normal batch)
      module: nodes.pose3d
      required: true
      delivery: $(if $(var realtime) latest reliable)
      params: {views: [cam0, cam1], cameras: $(var cameras), body: $(var body), out: $(var out),
               actor_height: $(var height), skeleton: $(var skeleton),
               fill_gaps: $(if $(var realtime) false true)}  # offline: short unsure gaps filled in the files
  - node:
      name: render
      scheduling: $(if $(var realtime) normal batch)
      module: nodes.render.node3d
      if: $(var render)
      nice: 10  # the heaviest node, off the pose latency path
      delivery: $(if $(var realtime) latest reliable)
      params: {views: [cam0, cam1], cameras: $(var cameras), view: $(var view), body: $(var body), out: $(var out),
               preview: $(var preview), actor_height: $(var height), skeleton: $(var skeleton),
               fill_gaps: $(if $(var realtime) false true)}  # motion.glb as pose3d's files
  - node:
      name: evaluate3d
      scheduling: $(if $(var realtime) normal batch)
      module: nodes.skeleton.evaluator
      if: $(var evaluate)
      nice: 5
      remap: {/camera/truth3d: /cam0/camera/truth3d}
      params: {body: $(var body), space: 3d}
  - node:
      name: record
      scheduling: $(if $(var realtime) normal batch)
      module: nodes.record
      if: $(var record)
      nice: 5
      params: {path: $(var out)/session.mcap}
  - node:
      name: foxglove
      module: nodes.foxglove
      unless: $(eq $(var foxglove) off)
      nice: 10  # a viewer: off the pose latency path, and `latest` so it never holds the graph up
      delivery: latest
      params: {port: $(var foxglove), idle: $(var foxglove_idle), views: [cam0, cam1]}
