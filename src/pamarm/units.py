"""The two angle conversions, named by the way they go. Inside pamarm angles are radians; degrees
appear only at the boundary (command line, CSV headers, reports, figures).

    angle_rad = angle_deg * RAD_PER_DEG
    angle_deg = angle_rad * DEG_PER_RAD
"""

import math

#: radians in one degree: multiply an angle in degrees by it to get radians
RAD_PER_DEG = math.pi / 180.0
#: degrees in one radian: multiply an angle in radians by it to get degrees
DEG_PER_RAD = 180.0 / math.pi
