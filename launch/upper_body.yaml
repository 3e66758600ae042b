# The seed's own tests: torso and arms only, on the upper-body model.
#   python -m launch upper_body.yaml                     # fake camera, waving
#   python -m launch upper_body.yaml source:=camera realtime:=true preview:=8080
summary: $(var out)/summary.json
launch:
  - arg: {name: source, default: synthetic, description: "synthetic | camera | device index | video | folder | .mcap"}
  - arg: {name: out, default: "runs/upper-$(now)", type: folder, description: output folder}
  - arg: {name: realtime, default: false, type: bool, description: "pace at the source rate, latest frame only"}
  - arg: {name: frames, default: 0, type: int, min: 0, description: stop after N frames}
  - arg: {name: render, default: true, type: bool, description: write render.mp4 and overlay.mp4}
  - arg: {name: record, default: false, type: bool, description: record session.mcap}
  - arg: {name: preview, default: "off", description: browser preview port or off}
  - arg: {name: motion, default: wave, description: fake camera motion}
  - arg: {name: filters, default: seed, description: colour table}
  - arg: {name: height, default: 1.75, type: float, min: 0.3, max: 3.0, description: "the actor's height in metres"}
  - arg: {name: skeleton, default: members, choices: [members, mixamo], description: joint names in the motion files}
  - include:
      file: full_body.yaml
      args: {source: $(var source), out: $(var out), realtime: $(var realtime), frames: $(var frames),
             render: $(var render), record: $(var record), preview: $(var preview), motion: $(var motion),
             filters: $(var filters), body: upper_body, height: $(var height), skeleton: $(var skeleton)}
