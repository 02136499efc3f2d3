"""Offline tools over the core: bag and video stabilization, reports, plots and the demo."""
