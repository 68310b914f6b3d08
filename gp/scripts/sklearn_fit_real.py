"""scikit-learn's twin of `cargo run --release -p gp --example fit_real`: the same residual
targets, kernel, bounds, jitter and normalisation, fitted with 0 and 10 restarts; prints the
median fit time of three runs and the log marginal likelihood of each (normalised targets, as
the Rust example prints it).

    pip install scikit-learn
    python3 gp/scripts/sklearn_fit_real.py [FILE [C]]
"""
import sys
import time
import warnings

import numpy as np
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

path = sys.argv[1] if len(sys.argv) > 1 else "data/triplets.csv"
if len(sys.argv) > 2:
    c = float(sys.argv[2])
else:
    # The dataset's own Gardiner constant, from the meta.json datagen wrote beside it.
    import json
    import os

    with open(os.path.join(os.path.dirname(path) or ".", "meta.json")) as f:
        c = json.load(f)["gardiner_c_rad"]
d = np.loadtxt(path, delimiter=",", skiprows=1)
xk, u, xn = d[:, 2], d[:, 3], d[:, 4]
m = np.abs(u)
g = np.where(m < 2 * c, 0.0, np.sign(u) * (4 * c**3 / np.maximum(m, 2 * c) ** 2 + m - 3 * c))
X = np.column_stack([xk, u])
X = (X - X.mean(0)) / X.std(0)  # the Rust side's normalize_x (population std)
y = xn - xk - g
warnings.filterwarnings("ignore")  # convergence warnings at the bounds
for restarts in (0, 10):
    times, lmls = [], []
    for seed in range(3):
        kernel = ConstantKernel(1.0, (1e-5, 1e5)) * RBF(1.0, (1e-5, 1e5)) + WhiteKernel(1e-2, (1e-10, 1.0))
        gp = GaussianProcessRegressor(
            kernel, alpha=1e-10, normalize_y=True, n_restarts_optimizer=restarts, random_state=seed
        )
        t = time.perf_counter()
        gp.fit(X, y)
        times.append(time.perf_counter() - t)
        lmls.append(gp.log_marginal_likelihood_value_)
    print(f"restarts {restarts}: {np.median(times):.3f} s, lml {', '.join(f'{v:.10f}' for v in lmls)}")
