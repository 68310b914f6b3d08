"""GPflow's SGPR beside ours on the same work: the data, the inducing inputs, the kernel and the
start that `cargo run --release -p bench --example sparse_reference` wrote to a folder, one
optimisation (scipy's L-BFGS-B, as GPflow's own Scipy optimiser runs it), the inducing inputs
fixed. Prints both bounds, both fit times and their ratio.

Normalisation as ours: inputs and targets to zero mean and unit (population) standard
deviation; the kernel `variance * SquaredExponential(lengthscale)`, the Gaussian likelihood's
variance the white noise, starting at (1, 1, 1e-2); jitter 1e-6 (GPflow's default).

    python3 -m venv target/gpflow && target/gpflow/bin/pip install gpflow tensorflow-cpu
    cargo run --release -p bench --example sparse_reference -- target/big20k/triplets.csv 16000 128
    target/gpflow/bin/python gp/scripts/gpflow_sgpr.py target/sgpr_ref
"""
import json
import os
import sys
import time

import numpy as np

os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
import gpflow  # noqa: E402
import tensorflow as tf  # noqa: E402

d = sys.argv[1] if len(sys.argv) > 1 else "target/sgpr_ref"
x = np.loadtxt(os.path.join(d, "x.csv"), delimiter=",")
y = np.loadtxt(os.path.join(d, "y.csv")).reshape(-1, 1)
z = np.loadtxt(os.path.join(d, "z.csv"), delimiter=",")
ours = json.load(open(os.path.join(d, "ours.json")))
xm, xs = x.mean(0), x.std(0)
ym, ys = y.mean(), y.std()
xn, yn, zn = (x - xm) / xs, (y - ym) / ys, (z - xm) / xs

kernel = gpflow.kernels.SquaredExponential(variance=1.0, lengthscales=1.0)
model = gpflow.models.SGPR((xn, yn), kernel=kernel, inducing_variable=zn, noise_variance=1e-2)
gpflow.set_trainable(model.inducing_variable, False)
t0 = time.perf_counter()
res = gpflow.optimizers.Scipy().minimize(
    model.training_loss, model.trainable_variables, options={"maxiter": 200}
)
secs = time.perf_counter() - t0
bound = float(model.elbo())
print(
    json.dumps(
        {
            "n": len(y),
            "m": len(z),
            "gpflow": {
                "bound": bound,
                "fit_s": secs,
                "iterations": int(res.nit),
                "variance": float(kernel.variance.numpy()),
                "lengthscale": float(kernel.lengthscales.numpy()),
                "noise": float(model.likelihood.variance.numpy()),
                "versions": {"gpflow": gpflow.__version__, "tensorflow": tf.__version__},
            },
            "ours": ours,
            "time_ratio": secs / ours["fit_s"],
            "bound_difference_relative": (ours["bound"] - bound) / abs(bound),
        },
        indent=2,
    )
)
