"""Stages 5 to 7, the lacing: where the seams are joined and how one string runs through them.

:mod:`.points` finds the merge point sets on the contour and :mod:`.seating`
seats their tunnels; :mod:`.areas` groups them into lacing areas and orders
them; :mod:`.route` threads the lacing string (skirt, connect, detour) through
the openings that :mod:`.opening` finds.
"""
