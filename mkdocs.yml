site_name: jaxad
site_description: Batched, differentiable adhesive dynamics of leukocytes in shear flow, in JAX
docs_dir: docs
site_dir: site
strict: true
exclude_docs: |
  gen_reference.py

theme:
  name: material
  font: false            # system fonts: the site needs no network to build or to read
  features:
    - navigation.sections
    - navigation.top
    - navigation.footer
    - search.highlight
    - content.code.copy
    - toc.follow

markdown_extensions:
  - tables
  - admonition
  - attr_list
  - md_in_html
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.details

plugins:
  - search
  - gen-files:
      scripts:
        - docs/gen_reference.py
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: null
            show_source: false
            show_root_heading: false
            show_root_toc_entry: false
            heading_level: 2
            members_order: source
            filters: ["!^_"]
            show_signature_annotations: false
            separate_signature: true
            merge_init_into_class: true
            show_if_no_docstring: false

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

nav:
  - Home: index.md
  - Guide:
      - Install: guide/install.md
      - A first state diagram: guide/first-diagram.md
      - Scenes and effects: guide/scenes.md
      - Sweeps and the store: guide/sweeps.md
      - Fitting: guide/fitting.md
      - On a Dask cluster: guide/cluster.md
      - On a GPU: guide/gpu.md
  - Reference:
      - Scene keys: reference/scene-keys.md
      - Command line: reference/cli.md
      - Python API:
          - reference/api/index.md
          - jaxad.scene: reference/api/scene.md
          - jaxad.timestep: reference/api/timestep.md
          - jaxad.presets: reference/api/presets.md
          - jaxad.simulate: reference/api/simulate.md
          - jaxad.sweep: reference/api/sweep.md
          - jaxad.adaptive: reference/api/adaptive.md
          - jaxad.analysis.refine: reference/api/analysis.refine.md
          - jaxad.analysis.partial_lattice: reference/api/analysis.partial_lattice.md
          - jaxad.analysis: reference/api/analysis.md
          - jaxad.plot: reference/api/plot.md
          - jaxad.fit_plots: reference/api/fit_plots.md
          - jaxad.fit: reference/api/fit.md
          - jaxad.fitdata: reference/api/fitdata.md
          - jaxad.fitsettings: reference/api/fitsettings.md
          - jaxad.fitproblem: reference/api/fitproblem.md
          - jaxad.estimators: reference/api/estimators.md
          - jaxad.uncertainty: reference/api/uncertainty.md
          - jaxad.differentiable: reference/api/differentiable.md
          - jaxad.parameters: reference/api/parameters.md
          - jaxad.state: reference/api/state.md
          - jaxad.step: reference/api/step.md
          - jaxad.formation_phase: reference/api/formation_phase.md
          - jaxad.integrators: reference/api/integrators.md
          - jaxad.kinetics_modes: reference/api/kinetics_modes.md
          - jaxad.pauses: reference/api/pauses.md
          - jaxad.validation: reference/api/validation.md
          - jaxad.checkpoint: reference/api/checkpoint.md
          - jaxad.reference: reference/api/reference.md
          - jaxad.reference_state: reference/api/reference_state.md
          - jaxad.numerics: reference/api/numerics.md
          - jaxad.units: reference/api/units.md
          - jaxad.published: reference/api/published.md
          - jaxad.physics.hydrodynamics: reference/api/physics.hydrodynamics.md
          - jaxad.physics.resistance_tables: reference/api/physics.resistance_tables.md
          - jaxad.physics.kinetics: reference/api/physics.kinetics.md
          - jaxad.physics.forces: reference/api/physics.forces.md
          - jaxad.physics.formation: reference/api/physics.formation.md
  - Design:
      - Overview: design/overview.md
      - The model: design/model.md
      - Algorithms: design/algorithms.md
      - Stability: design/stability.md
      - Units: design/units.md
  - Results:
      - Studies: results/studies.md
      - Accuracy: results/accuracy.md
      - Performance: results/performance.md
      - Sweeps, measured: results/sweeps.md
      - Gradients and fits: results/gradients.md
