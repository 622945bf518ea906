"""Figures (matplotlib, Agg backend): one module per verb family.

Imported only by the verbs that draw, so that start-up stays light.
"""
