"""Walking control: gait/footstep, ZMP, LIPM and preview-control references (:mod:`.reference`)."""
