"""Training what estimators learn from data (the paper's "Model training": noise models)."""
