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
  DEPENDENCIES std_msgs
)

# NumPy conversion and validation of these messages, shared by every node. It cannot live in the
# generated liom_msgs Python package (rosidl owns that directory), hence its own name.
ament_python_install_package(liom_msgs_codec)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
