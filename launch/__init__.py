"""Launch: parse a YAML launch description (spec), wire it (plan), run it (supervisor)."""
