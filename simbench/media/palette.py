"""The colours (RGB) of the failure pictures and the replays, one table so that both read alike."""

from simbench.scene.record import AgentType

BACKGROUND, ROAD, CONNECTOR, LANE_EDGE = (30, 33, 38), (78, 82, 90), (92, 96, 104), (150, 150, 150)
ROUTE = (90, 160, 255)  # the route centreline
EGO = (230, 40, 40)
PATH = (255, 120, 120)  # the executed path
PLAN, TRACKED = (255, 150, 0), (255, 60, 200)  # planned poses; the tracker's simulation of them
#: One colour per agent kind (the pictures also give each its own shape: top_view.py).
AGENT_COLORS = {AgentType.VEHICLE: (70, 130, 230), AgentType.PEDESTRIAN: (240, 200, 40), AgentType.BICYCLE: (60, 200, 120),
                AgentType.STATIC: (160, 160, 160)}
BICYCLE_MARK = (20, 60, 30)  # the line from a bicycle's centre to its front
RED_LIGHT, GREEN_LIGHT = (230, 30, 30), (40, 200, 60)
FUTURE_COLORS = [(120, 230, 120), (0, 200, 230), (200, 200, 255)]  # an eval scene's human and PDM-Closed futures
HIGHLIGHT = (255, 255, 255)  # the outline of the agent the ego hit, in the failure pictures
LEGEND_BACKGROUND, LEGEND_TEXT = (0, 0, 0), (235, 235, 235)  # the failure pictures' legend box and its text
