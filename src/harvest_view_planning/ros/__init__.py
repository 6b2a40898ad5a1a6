"""ROS adapters: message conversions, parameter loading and one class per node. Importing this
package needs a sourced ROS workspace; the core package does not."""
