# The launch files' default estimator parameter file: only what differs from the defaults, so
# that a motion profile's preset (profile:=NAME, config/profiles/NAME.yaml) applies. Add your own
# values here or pass estimator_params:=YOUR.yaml; they override the preset.
# config/estimator.yaml lists every default (pinning all of them also pins the profile's keys).
estimator:
  ros__parameters:
    world_frame_id: "odom"
    map_frame_id: "map"
