"""TorchScript export of the whole controller (filters, RMS, normalization, model, voting)."""
