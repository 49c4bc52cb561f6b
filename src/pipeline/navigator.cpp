#include "pipeline/navigator.hpp"

#include <stdexcept>

namespace orthonav::pipeline {

FilterNavigator::FilterNavigator(std::unique_ptr<estimation::Estimator> estimator) : estimator_(std::move(estimator)) {
  if (!estimator_) throw std::invalid_argument("FilterNavigator needs an estimator");
}

}  // namespace orthonav::pipeline
