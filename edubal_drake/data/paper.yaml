# EduBal parameters as printed in the paper (Framing et al., IFAC 2020): a template.
# Units: SI (kg, m, s, rad, V); degrees only where the key says _deg. See edubal_drake/params.py.
robot:
  m: 0.933                 # upper body mass [kg] (Table 1)
  r: 0.04                  # wheel radius [m] (Table 1)
  l: 0.0857                # axle to centre of mass [m] (Table 1)
  g: 9.81                  # gravity [m/s^2]
  equilibrium_tilt_deg: 10.5   # body tilt at equilibrium [deg] (Sec. 4.1)
  track_width: 0.18        # wheel separation [m] (assumption)
  wheel_mass: 0.0285       # one wheel [kg] (0.99 kg robot - 0.933 kg body, halved)
  wheel_width: 0.025       # tyre width [m] (assumption)
servo:
  K: 1.0                   # wheel-speed servo gain [-] (Sec. 2.2)
  t_em: 0.0994             # wheel-speed servo time constant [s] (Sec. 2.2)
motor:
  gain: 2.6                # identified motor gain [rad/s/V] (Eq. 5)
  tau: 0.038               # identified motor time constant [s] (Eq. 5)
  voltage_limit: 12.0      # [V]
pi_design:
  settling_time: 0.5       # dominant pole settling time [s] (Sec. 2.2)
  settling_band: 0.006737946999085467  # e^-5: settled after five time constants (docs/modeling.md)
  natural_frequency_max: 30.0  # [rad/s] (Sec. 2.2)
