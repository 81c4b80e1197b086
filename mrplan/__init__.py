"""mrplan: distributed mission planning for heterogeneous robot teams (public API)."""
