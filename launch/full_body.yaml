# The whole product: fake camera (or a camera, a video, an image folder, a .mcap log)
# -> segment -> components -> skeleton -> render + overlay, with recording and a summary.
#
#   python -m launch full_body.yaml                               # fake actor waving, 300 frames
#   python -m launch full_body.yaml source:=camera realtime:=true preview:=8080
#   python -m launch full_body.yaml source:=clip.mp4 out:=out/clip render:=false
#   python -m launch --show-args full_body.yaml
#
# Outputs in out:=DIR (default runs/<stamp>): motion.csv, motion.bvh, motion.glb, render.mp4,
# overlay.mp4, session.mcap (record:=true), summary.json.
summary: $(var out)/summary.json
launch:
  - arg: {name: source, default: synthetic, description: "synthetic | camera | device index | video file | image folder | .mcap log (a split log: its _0 file or its folder)"}
  - arg: {name: out, default: "runs/$(now)", type: folder, description: output folder}
  - arg: {name: realtime, default: false, type: bool, description: "true: pace at the source rate, keep only the latest frame; false: lossless, as fast as possible, and the motion files solved both ways at the end"}
  - arg: {name: frames, default: 0, type: int, min: 0, description: "stop after N frames (0 = whole source; the fake camera: 300)"}
  - arg: {name: render, default: true, type: bool, description: write render.mp4 and overlay.mp4}
  - arg: {name: record, default: false, type: bool, description: "record every topic to session.mcap"}
  - arg: {name: record_split, default: "off", pattern: "(?i)^(off|[0-9]+(\\.[0-9]+)?(b|kb|mb|gb|s|min|h)(,[0-9]+(\\.[0-9]+)?(b|kb|mb|gb|s|min|h))?)$",
          description: "split the log (session_0.mcap, session_1.mcap, ...) at a size (256MB; B, KB, MB, GB), a source time (60s; s, min, h), or both (256MB,60s); or off: one session.mcap"}
  - arg: {name: respawn, default: false, type: bool, description: "restart segment and components when they die or stall past stall_timeout (chaos runs: bench/chaos.py)"}
  - arg: {name: stall_timeout, default: 0, type: float, min: 0, description: "seconds a stalled segment or components may hang before the watchdog acts (0 = only named)"}
  - arg: {name: evaluate, default: true, type: bool, description: "compare the pose with the source's truth (the fake camera, a log of it) in summary.json"}
  - arg: {name: preview, default: "off", description: "port for the live browser preview on 127.0.0.1, or off"}
  - arg: {name: foxglove, default: "off", description: "port for the live Foxglove bridge (Foxglove app: open connection ws://127.0.0.1:PORT; layout launch/foxglove_layout.json), or off"}
  - arg: {name: foxglove_idle, default: true, type: bool, description: "the bridge runs only on CPU the graph leaves over (SCHED_IDLE); false: at nice 10, for a machine busy with other work, where an idle viewer gets no frames"}
  - arg: {name: motion, default: wave, description: "fake camera motion: wave, arms_up_down, jumping_jack, walk, cross_arms, squat, turn, a .bvh file, or real 3-D motion capture mocap:NAME[@YAW] (DeepMimic clips: walk, run, jump, dance_a, kick, getup_faceup, ...; FILE.bvh@YAW)"}
  - arg: {name: preset, default: plain, description: "fake camera realism: plain, mild, studio (grey clutter, a hidden forearm), hard (a user's room: a photo behind, marker-coloured things, shop fabrics, room light, webcam; calibrate the filters)"}
  - arg: {name: filters, default: seed, description: "colour table: seed, seed-demo, or a YAML file (python -m nodes.segment.calibrate)"}
  - arg: {name: follow, default: false, type: bool, description: "follow each colour's drift with the light during the run (segment: nodes/segment/drift.py)"}
  - arg: {name: body, default: full_body, description: "body model: full_body, upper_body, or a YAML file"}
  - arg: {name: height, default: 1.75, type: float, min: 0.3, max: 3.0, description: "the actor's height in metres: the scale of motion.bvh and motion.glb"}
  - arg: {name: skeleton, default: members, choices: [members, mixamo], description: "joint names in motion.bvh and motion.glb: members (ours) or mixamo (Hips, Spine, LeftArm, ...: retargets as it is)"}
  - arg: {name: capture_on, default: "", description: "the machine (of a launch file's machines: map that includes this one) that runs capture and segment; empty: the launcher's"}
  - node:
      name: capture
      scheduling: $(if $(var realtime) normal batch)
      machine: $(var capture_on)
      module: nodes.capture
      required: true
      params: {source: $(var source), realtime: $(var realtime), frames: $(var frames), motion: $(var motion),
               preset: $(var preset), body: $(var body)}
  - node:
      name: segment
      scheduling: $(if $(var realtime) normal batch)
      machine: $(var capture_on)
      module: nodes.segment
      required: true
      respawn: $(var respawn)
      max_respawns: 20
      stall_timeout: $(var stall_timeout)
      delivery: $(if $(var realtime) latest reliable)
      params: {filters: $(var filters), follow: $(var follow)}
  - node:
      name: components
      scheduling: $(if $(var realtime) normal batch)
      module: nodes.components
      required: true
      respawn: $(var respawn)
      max_respawns: 20
      stall_timeout: $(var stall_timeout)
      delivery: $(if $(var realtime) latest reliable)
      params: {body: $(var body), spare: 12}
  - node:
      name: skeleton
      scheduling: $(if $(var realtime) normal batch)
      module: nodes.skeleton
      required: true
      delivery: $(if $(var realtime) latest reliable)
      params: {body: $(var body), out: $(var out), actor_height: $(var height), skeleton: $(var skeleton),
               both_ways: $(if $(var realtime) false true),  # offline: the motion files from both passes
               limb_scaled: $(if $(var realtime) false true)}  # ...and the scale held by the limbs' widths
  - node:
      name: evaluate
      scheduling: $(if $(var realtime) normal batch)
      module: nodes.skeleton.evaluator
      if: $(var evaluate)
      nice: 5  # off the latency path: yields the CPU to capture -> skeleton
      params: {body: $(var body), motion_file: $(var out)/motion.csv}
  - node:
      name: render
      scheduling: $(if $(var realtime) normal batch)
      module: nodes.render
      if: $(var render)
      nice: 10  # the heaviest node, off the pose latency path
      delivery: $(if $(var realtime) latest reliable)
      params: {body: $(var body), out: $(var out), preview: $(var preview), actor_height: $(var height),
               skeleton: $(var skeleton), glb_motion: $(var out)/motion.csv}  # motion.glb as the motion files
  - node:
      name: record
      scheduling: $(if $(var realtime) normal batch)
      module: nodes.record
      if: $(var record)
      nice: 5
      params: {path: $(var out)/session.mcap, split: $(var record_split)}
  - node:
      name: foxglove
      module: nodes.foxglove
      unless: $(eq $(var foxglove) off)
      nice: 10  # a viewer: off the pose latency path, and `latest` so it never holds the graph up
      delivery: latest
      params: {port: $(var foxglove), idle: $(var foxglove_idle)}
