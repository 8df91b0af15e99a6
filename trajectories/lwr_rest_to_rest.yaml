# Rest-to-rest motion of the KUKA LWR like the seed's Sec. V: a degree-7 polynomial
# per joint with zero velocity, acceleration and jerk at both ends, T = 4 s, sampled
# every 0.01 s (401 samples). Peak speed = 35/16 * |goal - start| / T: here between
# 93 and 118 deg/s. Inside the LWR's ranges (+-170 deg joints 1, 3, 5, 7; +-120 deg 2, 4, 6).
name: lwr-rest-to-rest
unit: deg
duration: 4.0
sample_time: 0.01
start: [-100, -90, 110, -100, -90, 90, -110]
goal: [100, 90, -100, 80, 100, -80, 105]
