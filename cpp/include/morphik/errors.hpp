// morphik's exceptions: every error thrown on purpose for bad input derives from morphik::Error (a
// std::runtime_error), with a one-line message naming the culprit and the fields of the Python class of the same
// name (morphik.errors), which the Python bindings translate:
//
//   morphik::Error              MorphikError
//   ├── UnsupportedJoint        UnsupportedJoint   a chain joint that is not revolute or continuous, or is a mimic joint
//   ├── UnknownFrame            UnknownFrame       a tip or base frame the model lacks (lists close names)
//   ├── InvalidChain            InvalidChain       a DoF outside 6-9, a base not above the tip, bad limits or geometry
//   ├── InvalidTarget           InvalidTarget      a target that is not a finite rigid transform
//   ├── InvalidArgument         InvalidArgument    a wrong-size q_init, a bad option or count
//   └── CheckpointError         CheckpointError    a weights file that is missing, unreadable or of another model
#pragma once
#include <stdexcept>
#include <string>
#include <utility>

namespace morphik {

class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& message) : std::runtime_error(message) {}
};

class UnsupportedJoint : public Error {
 public:
  UnsupportedJoint(const std::string& message, std::string joint, std::string kind)
      : Error(message), joint(std::move(joint)), kind(std::move(kind)) {}
  std::string joint;  // the joint's name in the model
  std::string kind;   // "prismatic", "spherical", "mimic", ... (Pinocchio's shortname where no kind is known)
};

class UnknownFrame : public Error {
 public:
  UnknownFrame(const std::string& message, std::string frame, std::string role)
      : Error(message), frame(std::move(frame)), role(std::move(role)) {}
  std::string frame;  // the name asked for
  std::string role;   // "tip" or "base"
};

class InvalidChain : public Error {
 public:
  using Error::Error;
};

class InvalidTarget : public Error {
 public:
  using Error::Error;
};

class InvalidArgument : public Error {
 public:
  using Error::Error;
};

class CheckpointError : public Error {
 public:
  CheckpointError(const std::string& message, std::string path) : Error(message), path(std::move(path)) {}
  std::string path;
};

}  // namespace morphik
