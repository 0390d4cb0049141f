"""Judging forecasters on held-out months: rolling-origin forecasts, hit rate, PAI, deviance."""
