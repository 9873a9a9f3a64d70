# The in-process variant: the SITL flies its own agents (one instance per
# vehicle inside the process); the mission goes to the vehicles themselves.
#   docker compose -f docker/compose.yml -f docker/compose.inprocess.yml up
# The agent containers are put in a profile nobody enables.
services:
  sitl:
    environment:
      SWARMGATE_EXTERNAL: "false"
  agent-1: {profiles: ["gateway"]}
  agent-2: {profiles: ["gateway"]}
  agent-3: {profiles: ["gateway"]}
  agent-4: {profiles: ["gateway"]}
  agent-5: {profiles: ["gateway"]}
  mission:
    command: ["python", "/opt/examples/centre_mission.py", "--connect", "tcp:sitl:5760", "--wait", "60", "--timeout", "240"]
