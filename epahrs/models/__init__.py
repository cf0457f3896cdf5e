"""Models written with the toolkit: ``default``, the built-in estimator as a model file."""
