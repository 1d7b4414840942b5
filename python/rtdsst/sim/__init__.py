"""Integrated numerical simulation of the ES, ESS and full-soil systems (Newmark-beta)."""
