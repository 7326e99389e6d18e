"""Motion capture onto the canonical 22 joints: joint maps per skeleton, retargeting, 20 fps resampling and
the prior's training archive."""
