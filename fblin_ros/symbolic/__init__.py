"""The general case (lecture section 3): symbolic SISO/MIMO input–output feedback linearization.

``load_model`` / ``Model`` describe ``ẋ = f(x) + g(x) u, y = h(x)``; ``derive`` computes Lie
derivatives, relative degree, decoupling matrix, the linearizing law, the normal form and the zero
dynamics (with dynamic extension when ``G`` is singular); ``Derivation.compile`` generates fast
plain-float callables; ``save_derivation`` / ``load_derivation`` write and read it as JSON
(``fblin derive --json``). Nothing here imports ROS.
"""
from fblin_ros.symbolic.derive import (CompiledDerivation, Derivation, NormalForm, OutputDegree,
                                       SingularDecoupling, derive, extend_model,
                                       find_dynamic_extension, lie_derivative, normal_form)
from fblin_ros.symbolic.model import Model, load_model, model_from_dict
from fblin_ros.symbolic.parse import ModelError, parse_expression
from fblin_ros.symbolic.serialize import derivation_from_json, derivation_to_json, load_derivation, \
    save_derivation

__all__ = ["CompiledDerivation", "Derivation", "Model", "ModelError", "NormalForm",
           "OutputDegree", "SingularDecoupling", "derive", "extend_model",
           "find_dynamic_extension", "lie_derivative", "load_model", "model_from_dict",
           "normal_form", "parse_expression", "derivation_from_json", "derivation_to_json",
           "load_derivation", "save_derivation"]
