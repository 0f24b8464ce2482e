# Fingertip FSR calibration (read by CalibrationConfig.from_parameters on the mapping under
# `sensor:`).  ROS-parameter style: the lead merges this block into the node configs under
# <node>: ros__parameters:, giving parameters such as sensor.finger_1.c.  Units SI: newtons,
# ohms, volts, seconds, hertz.  Every float has a decimal point so ROS types it as double.
#
# Model (docs/sensors.md): code -> V = code/1024 * vref_v -> R_fsr = R * (supply_v - V)/V
# -> G = 1e6/R_fsr [uS] -> F = c * G^d [N], clipped at f_max_n, minus the tare.
# c and d below are the simulator's fingertips (sensor/fsr_model.py DEFAULT_FINGERTIPS; a
# test keeps them equal).  A real hand must be calibrated per fingertip, in its pad, with
# `calibrate_fsr bench.csv` (prints a block like the finger_* ones here).
sensor:
  filter_cutoff_hz: 30.0     # first-order low-pass on the force; 0.0 = off
  tare_duration_s: 0.25      # averaging window of a tare (fingers open)
  max_tare_n: 1.0            # refuse a tare whose zero exceeds this: something touches
  finger_1:
    divider_resistor_ohm: 10000.0  # fixed resistor A0->GND; the firmware reports 10000
    vref_v: 5.0              # ADC reference (AVcc)
    supply_v: 5.0            # divider supply (5 V rail: ratiometric with vref_v)
    c: 0.0125                # F = c * G^d, F in N, G in microsiemens
    d: 1.35
    f_max_n: 15.0            # readings above are clipped and flagged saturated
    tare_n: 0.0              # zero used until the first tare
  finger_2:
    divider_resistor_ohm: 10000.0
    vref_v: 5.0
    supply_v: 5.0
    c: 0.02
    d: 1.22
    f_max_n: 15.0
    tare_n: 0.0
  finger_3:
    divider_resistor_ohm: 10000.0
    vref_v: 5.0
    supply_v: 5.0
    c: 0.009
    d: 1.45
    f_max_n: 15.0
    tare_n: 0.0
