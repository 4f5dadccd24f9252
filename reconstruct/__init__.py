"""Reconstruction after Lensch et al.: BRDF models, rasterization, lumitexels, fitting."""
