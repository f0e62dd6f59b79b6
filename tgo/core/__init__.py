"""Foundations every layer uses: config fields that check themselves, trajectory helpers, the package's data and version."""
