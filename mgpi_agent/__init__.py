"""MGpi agent: the imitation learner and its KPM gate."""
