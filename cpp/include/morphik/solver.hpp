// morphik from C++: include this header alone for morphik::Solver over a pinocchio::Model.
//
//   #include <morphik/solver.hpp>
//   morphik::Solver solver(model, "tool0");                    // base "": the model's root; the shipped prior
//   morphik::IKResult r = solver.solve(target);                // target: pinocchio::SE3 in the base frame
//   morphik::IKResult r = solver.solve(target, q_init);        // tracking, q_init of size model.nq
//   std::vector<morphik::IKResult> s = solver.sample(target, 128);
//
// It declares Solver, SolverOptions, IKResult and morphik::Error with its subclasses (morphik/chain_solver.hpp,
// morphik/errors.hpp) and the header-only Pinocchio import (morphik/pinocchio.hpp): a program links
// morphik::morphik and pinocchio::pinocchio; the morphik library itself does not link Pinocchio.
#pragma once
#include "morphik/chain_solver.hpp"
#include "morphik/errors.hpp"
#include "morphik/pinocchio.hpp"
