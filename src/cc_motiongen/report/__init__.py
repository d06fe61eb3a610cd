"""cc_motiongen.report: the PNG/HTML report of a generation folder (render.render_report)."""
