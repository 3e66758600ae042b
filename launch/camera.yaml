# One camera of a rig: capture -> segment -> components -> skeleton, its topics as full_body.yaml's.
# Included once per camera with a namespace (two_cameras.yaml), so camera NAME's nodes are NAME_capture, ...
# and its topics /NAME/camera/image, /NAME/segment/labels, /NAME/markers, /NAME/body/pose (DESIGN.md).
#   python -m launch --print two_cameras.yaml      # the whole rig's graph
launch:
  - arg: {name: view, description: "this camera's name in cameras.yaml (cam0, cam1, ...)"}
  - arg: {name: source, default: synthetic, description: "synthetic (the fake rig films the actor as this camera) | camera | device index | video file | image folder | .mcap log"}
  - arg: {name: cameras, default: fake, description: "the rig's cameras.yaml, or fake (the fake rig)"}
  - arg: {name: realtime, default: false, type: bool}
  - arg: {name: frames, default: 0, type: int, min: 0}
  - arg: {name: motion, default: "mocap:dance_a"}
  - arg: {name: preset, default: plain}
  - arg: {name: filters, default: seed}
  - arg: {name: body, default: full_body}
  - node:
      name: capture
      scheduling: $(if $(var realtime) normal batch)
      module: nodes.capture
      required: true
      params: {source: $(var source), realtime: $(var realtime), frames: $(var frames), motion: $(var motion),
               preset: $(var preset), body: $(var body), view: $(var view), cameras: $(var cameras)}
  - node:
      name: segment
      scheduling: $(if $(var realtime) normal batch)
      module: nodes.segment
      required: true
      delivery: $(if $(var realtime) latest reliable)
      params: {filters: $(var filters)}
  - node:
      name: components
      scheduling: $(if $(var realtime) normal batch)
      module: nodes.components
      required: true
      delivery: $(if $(var realtime) latest reliable)
      params: {body: $(var body), spare: 6}  # fewer than one camera's 12: the 3-D identification takes every
      # view's blobs (bench/pose3d.py's hard takes with 12: 11.77 -> 16.98 deg, swaps 5 -> 8; its CAMERA_COMPONENTS)
  - node:
      name: skeleton
      scheduling: $(if $(var realtime) normal batch)
      module: nodes.skeleton
      required: true
      delivery: $(if $(var realtime) latest reliable)
      params: {body: $(var body), whole_torso: false, foreshortened: false}  # each view's 2-D pose: the 3-D prior
