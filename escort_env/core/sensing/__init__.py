"""What the vehicles know: disturbances between truth and measurement (currents, sensor noise,
model mismatch, thruster lag, the acoustic channel), the acoustic message and each vehicle's
navigation filter."""
