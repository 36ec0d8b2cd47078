# The API reference, built from the docstrings (mkdocstrings, static analysis:
# nothing is imported).  One page per layer of tests/test_layers.py.
#   pip install -e '.[test]' && mkdocs build --strict     (or: mkdocs serve)
# tests/test_docs.py builds it with warnings as errors in every test run.
site_name: gridjax
site_description: Variational barrier grid generation with JAX (Ivanenko's lectures)
docs_dir: docs
site_dir: site
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            # the docstrings are prose with the book's equation numbers, not
            # Google/NumPy sections: shown as written
            docstring_style: null
            show_source: false
            show_root_heading: true
            members_order: source
            show_submodules: false
nav:
  - Home: index.md
  - 'Layer 0: errors and small-matrix helpers': api/layer0.md
  - 'Layer 1: meshes': api/layer1.md
  - 'Layer 2: cell decompositions, test domains': api/layer2.md
  - 'Layer 3: functionals, FD baselines, quality measures': api/layer3.md
  - 'Layer 4: assembly, sharding': api/layer4.md
  - 'Layer 5: boundary curves and redistribution': api/layer5.md
  - 'Layer 6: solvers': api/layer6.md
  - 'Layer 7: recipes and drivers': api/layer7.md
  - 'Layer 8: io, plotting, CLI, the top package': api/layer8.md
  - 'Layer 9: applications of the book (physics on the public API; nothing imports them)': api/layer9.md
