cmake_minimum_required(VERSION 3.7)
project(harvest_view_planning)

# Messages only need std_msgs and geometry_msgs at build time; sensor_msgs, trajectory_msgs and
# visualization_msgs are used at run time by the Python nodes (see package.xml).
find_package(catkin REQUIRED COMPONENTS message_generation std_msgs geometry_msgs)

catkin_python_setup()

add_message_files(FILES
  ViewAction.msg
  TargetVisibility.msg
  IkStatus.msg
  PlannerState.msg
  Detection2D.msg
  Detection2DArray.msg
)

add_service_files(FILES
  ResetScene.srv
  SolveIK.srv
  StartEpisode.srv
)

generate_messages(DEPENDENCIES std_msgs geometry_msgs)

catkin_package(CATKIN_DEPENDS message_runtime std_msgs geometry_msgs)

catkin_install_python(PROGRAMS
  scripts/hvp
  scripts/sim_node
  scripts/ik_node
  scripts/teleop
  scripts/recorder_node
  scripts/expert_node
  scripts/planner_node
  scripts/detector_node
  scripts/demo_node
  scripts/rviz_if_available
  DESTINATION ${CATKIN_PACKAGE_BIN_DESTINATION}
)

install(DIRECTORY launch config rviz urdf models
  DESTINATION ${CATKIN_PACKAGE_SHARE_DESTINATION}
)

if(CATKIN_ENABLE_TESTING)
  # Debian ships rostest without its CMake config; register the .test files when it is there.
  find_package(rostest QUIET)
  if(rostest_FOUND)
    file(GLOB HVP_ROSTESTS "${CMAKE_CURRENT_SOURCE_DIR}/test/rostest/*.test")
    foreach(t ${HVP_ROSTESTS})
      add_rostest(${t})
    endforeach()
  endif()
  # Unit and ROS-level tests run with pytest (make test); catkin runs them the same way.
  add_custom_target(run_tests_${PROJECT_NAME}_pytest
    COMMAND ${CMAKE_COMMAND} -E chdir ${CMAKE_CURRENT_SOURCE_DIR} python3 -m pytest test)
endif()
