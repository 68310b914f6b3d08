"""scikit-learn's reference on every split of the default cross-validation: the regression
test's outside values (`tests/sklearn_lml.json`, read by `tests/tests/regression.rs`).

On each of the 4 shuffle splits and 5 folds that `bench cv` draws (the splits, their seed, the
test fraction and the restart count come from `cv_splits`, and are recorded with a SHA-256 of
the splits, so the reference is tied to all of them and not only to the data), it computes
independently of the Rust code:

- Gardiner's test RMSE: `x[k+1]` predicted as `x[k] + g(u[k])`, `g` Gardiner's equation with
  the dataset's `c` (DESIGN.md), in numpy;
- the paper's GP: residual targets `x[k+1] - x[k] - g(u[k])`, inputs `[x[k], u[k]]` normalised
  by the training set's mean and population standard deviation, `C * RBF + White` with the
  Rust side's bounds, jitter 1e-10, normalised targets, the same restart count,
  `random_state = 0`: its log marginal likelihood and test RMSE;
- the history-aware GP: inputs `[x[k], u[k], h[k]]` (`h` the largest loaded angle before the
  bend, each sequence replayed from the flat webbing), `C * RBF(ARD) + White` with the noise
  floor 1e-4: its log marginal likelihood and test RMSE.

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
seq, step, xk, u, xn = d[:, 0], d[:, 1], d[:, 2], d[:, 3], d[:, 4]
m = np.abs(u)
g = np.where(m < 2 * c, 0.0, np.sign(u) * (4 * c**3 / np.maximum(m, 2 * c) ** 2 + m - 3 * c))
# The plastic history: 0 at each sequence's start, then the largest loaded angle so far.
h = np.zeros_like(xk)
run = 0.0
for i in range(len(xk)):
    if step[i] == 0:
        run = 0.0
    h[i] = run
    run = max(run, xk[i] + u[i])
y_all = xn - xk - g
warnings.filterwarnings("ignore")  # convergence warnings at the bounds


def rmse(e):
    return float(np.sqrt(np.mean(e**2)))


def fit_test(X_all, kernel, train, test):
    X = X_all[train]
    mu, sd = X.mean(0), X.std(0)
    gp = GaussianProcessRegressor(
        kernel, alpha=1e-10, normalize_y=True, n_restarts_optimizer=splits["restarts"], random_state=0
    )
    gp.fit((X - mu) / sd, y_all[train])
    pred = xk[test] + g[test] + gp.predict((X_all[test] - mu) / sd)
    return round(float(gp.log_marginal_likelihood_value_), 6), rmse(pred - xn[test])


def split(train, test):
    train, test = np.array(train), np.array(test)
    lml, gp_rad = fit_test(
        np.column_stack([xk, u]),
        ConstantKernel(1.0, (1e-5, 1e5)) * RBF(1.0, (1e-5, 1e5)) + WhiteKernel(1e-2, (1e-10, 1.0)),
        train,
        test,
    )
    lml_h, gp_h_rad = fit_test(
        np.column_stack([xk, u, h]),
        ConstantKernel(1.0, (1e-5, 1e5)) * RBF([1.0, 1.0, 1.0], (1e-5, 1e5)) + WhiteKernel(1e-2, (1e-4, 1.0)),
        train,
        test,
    )
    return {
        "lml": lml,
        "gardiner_rad": rmse(xk[test] + g[test] - xn[test]),
        "gp_rad": gp_rad,
        "lml_history": lml_h,
        "gp_history_rad": gp_h_rad,
    }


canon = json.dumps(
    [splits["trials"], splits["trials_test"], splits["folds"], splits["folds_test"]], separators=(",", ":")
)
out = {
    "versions": {"scikit-learn": sklearn.__version__, "numpy": np.__version__, "python": sys.version.split()[0]},
    "data": data,
    "csv_sha256": hashlib.sha256(open(data, "rb").read()).hexdigest(),
    "c_rad": c,
    "seed": splits["seed"],
    "restarts": splits["restarts"],
    "test_fraction": splits["test_fraction"],
    "splits_sha256": hashlib.sha256(canon.encode()).hexdigest(),
    "trials": [split(a, b) for a, b in zip(splits["trials"], splits["trials_test"])],
    "folds": [split(a, b) for a, b in zip(splits["folds"], splits["folds_test"])],
}
print(json.dumps(out, indent=2))
