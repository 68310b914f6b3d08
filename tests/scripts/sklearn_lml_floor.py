"""scikit-learn's log marginal likelihood on every training set of the default cross-validation
(the regression test's independent floor, `tests/golden.json` -> `sklearn_lml`).

Fits, on each of the 4 shuffle splits and 5 folds that `bench cv` draws, the same GP as the Rust
side: residual targets `x[k+1] - x[k] - g(u[k])` (Gardiner with the dataset's `c`), inputs
`[x[k], u[k]]` normalised by the training set's mean and population standard deviation,
`C * RBF + White` with the same bounds, jitter 1e-10, normalised targets, 10 restarts,
`random_state = 0`. Prints JSON with the likelihoods and the versions used.

    pip install scikit-learn
    cargo run --release -p bench --example cv_splits > target/cv_splits.json
    python3 tests/scripts/sklearn_lml_floor.py target/cv_splits.json > tests/sklearn_lml.json
"""
import hashlib
import json
import sys
import warnings

import numpy as np
import sklearn
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

splits = json.load(open(sys.argv[1] if len(sys.argv) > 1 else "target/cv_splits.json"))
data = sys.argv[2] if len(sys.argv) > 2 else "data/triplets.csv"
c = splits["c_rad"]
d = np.loadtxt(data, delimiter=",", skiprows=1)
xk, u, xn = d[:, 2], d[:, 3], d[:, 4]
m = np.abs(u)
g = np.where(m < 2 * c, 0.0, np.sign(u) * (4 * c**3 / np.maximum(m, 2 * c) ** 2 + m - 3 * c))
X_all = np.column_stack([xk, u])
y_all = xn - xk - g
warnings.filterwarnings("ignore")  # convergence warnings at the bounds


def lml(train):
    X = X_all[train]
    X = (X - X.mean(0)) / X.std(0)
    kernel = ConstantKernel(1.0, (1e-5, 1e5)) * RBF(1.0, (1e-5, 1e5)) + WhiteKernel(1e-2, (1e-10, 1.0))
    gp = GaussianProcessRegressor(
        kernel, alpha=1e-10, normalize_y=True, n_restarts_optimizer=splits["restarts"], random_state=0
    )
    gp.fit(X, y_all[train])
    return round(float(gp.log_marginal_likelihood_value_), 6)


out = {
    "versions": {"scikit-learn": sklearn.__version__, "numpy": np.__version__, "python": sys.version.split()[0]},
    "data": data,
    "csv_sha256": hashlib.sha256(open(data, "rb").read()).hexdigest(),
    "c_rad": c,
    "trials": [lml(t) for t in splits["trials"]],
    "folds": [lml(f) for f in splits["folds"]],
}
print(json.dumps(out, indent=2))
