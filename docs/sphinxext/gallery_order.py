"""Order of the gallery: from a first pipeline to the paper's experiments."""

ORDER = [
    "plot_quick_start.py",
    "plot_model_selection.py",
    "plot_context_range.py",
    "plot_inference_methods.py",
    "plot_attributes.py",
    "plot_find_objects.py",
    "plot_cornell_table1.py",
]


class ExampleOrder:
    """Sort key for ``within_subsection_order``: listed files first, then by name."""

    def __init__(self, src_dir):
        self.src_dir = src_dir

    def __call__(self, filename):
        rank = ORDER.index(filename) if filename in ORDER else len(ORDER)
        return (rank, filename)

    def __repr__(self):  # sphinx-gallery hashes the config through repr
        return f"{type(self).__name__}()"
