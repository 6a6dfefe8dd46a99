"""scikit-learn tags of the estimators whose X is a list of scenes or scene graphs."""


def scene_tags(tags):
    """``tags`` (scikit-learn's ``Tags``) set for X a list of Scene or SceneGraph.

    No 2-D array and no sparse input; y is optional (ignored, or the graphs'
    own labels); a transformer's output, scenes or graphs, holds no array of
    X's dtype.
    """
    tags.input_tags.two_d_array = False
    tags.input_tags.sparse = False
    tags.target_tags.required = False
    if tags.transformer_tags is not None:
        tags.transformer_tags.preserves_dtype = []
    return tags
