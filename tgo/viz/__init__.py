"""Visualization: Rerun recordings and their blueprints, matplotlib figures."""
