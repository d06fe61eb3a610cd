"""cc_motiongen.output: the generation folder that ``cc-motiongen generate`` writes."""
