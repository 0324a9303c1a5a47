"""The paper's experiments, reproduced on this project's seeded maps."""
