cmake_minimum_required(VERSION 3.16)
project(liom_msgs)

find_package(ament_cmake REQUIRED)
find_package(ament_cmake_python REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/AgentObservation.msg"
  "msg/AgentAction.msg"
  "msg/AgentEmbedding.msg"
  "msg/OpponentObservation.msg"
  "msg/OpponentAction.msg"
  "msg/OpponentEpisode.msg"
  "msg/Tensor.msg"
  "msg/ModelUpdate.msg"
  "msg/ArenaSpec.msg"
  DEPENDENCIES std_msgs
)

# The Python side of these interfaces (NumPy batches, validated conversion, topics and QoS, the
# nodes' run loop), shared by every node. It cannot live in the generated liom_msgs Python package
# (rosidl owns that directory), hence its own name.
ament_python_install_package(liom_msgs_py)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
