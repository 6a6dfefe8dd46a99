"""Reproduce Table 1 of Koppula et al. (2011) on the real Cornell features.

    python benchmarks/cornell_table1.py --data ../shared/data/cornell [--json out.json]
        [--kind home|office] [--rows chance,svm_node_only_image,...] [--C 100]
        [--C-grid 0.1,0.3,1,3] [--edge-scale 1] [--train-inference qpbo] [--loss micro]
        [--max-iter 1000] [--tol 0.005] [--stabilization 0.1] [--time-limit 10]
        [--pairwise-scale 1] [--n-jobs 2]
        [--edge-features paper|paper+occupancy|file] [--node-stacking none|forest]
        [--random-state 0] [--bootstrap 0] [--inner-repeats 1] [--outer-shuffle SEED[,SEED...]]

(the values shown are the defaults, the settings of the README's figures).

4-fold cross-validation on the authors' split, figures averaged over folds as
in the paper.  C is chosen per outer fold by an inner 3-fold GroupKFold on the
training scenes (as the paper chose it by cross-validation) unless ``--C`` is
given.  The node-only rows on feature subsets use the raw node features,
binned as the authors did (10 quantile stumps fitted on the training folds).
The MRF rows use the paper's edge features E1-E8, E1-E2 associative
(``--edge-features paper+occupancy``: and the authors' occupancy value;
``file``: all 43 of the files, split as their header says).  Several
comma-separated edge-feature sets, losses (``--loss micro,macro``) or node
features (``--node-stacking none,forest``: the binned bits, or those and a
random forest's cross-fitted class probabilities) or cutting-plane
tolerances (``--tol 0.005,0.02``: a looser one stops the learner sooner) are
chosen among by the inner search, with C.
``--bootstrap N`` adds a 95 % interval to every figure, from N resamples of
each fold's test scenes (with replacement).  ``--inner-repeats N`` repeats the
inner CV on shuffled folds; ``--outer-shuffle SEED`` replaces the authors' split
by a shuffled 4-fold split of the scenes, and several comma-separated seeds
give the table averaged over their splits, with the spread.
A directory with only raw node features for a kind gets the node-only rows
with a 4-fold GroupKFold by scene; the rows that need edges are skipped.

The work is done by :mod:`sklearn_scenecrf.experiments` (also run by
``scenecrf reproduce``); this script keeps the benchmark's command line.
"""

import argparse
import sys
import warnings

from sklearn_scenecrf.experiments import add_arguments, run_from_args


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(p, data_required=True)
    args = p.parse_args(argv)

    def log(msg):
        print(msg, file=sys.stderr, flush=True)

    try:
        return run_from_args(args, log)["rows"]
    except ValueError as exc:  # bad data or settings: one line, as the CLI gives
        sys.exit(f"error: {exc}")


if __name__ == "__main__":
    warnings.simplefilter("once")
    main()
