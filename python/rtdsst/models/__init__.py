"""Structural models of the substructures (soil FE model, its reduction, the ES model)."""
