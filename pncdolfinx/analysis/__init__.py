"""Post-processing on plain arrays: band gaps, fluxes, spectra, Q factors."""
