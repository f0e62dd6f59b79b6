"""Banded linear algebra: band storage, prefix scans and the batched (block-)banded Cholesky solves."""
