# Conda environment for uvbrdf (the same dependencies and ranges as pyproject.toml; a test checks it).
#   conda env create -f environment.yml && conda activate uvbrdf
name: uvbrdf
channels:
  - conda-forge
dependencies:
  - python>=3.11
  - pip
  - numpy>=1.26,<3
  - scipy>=1.11,<2
  - scikit-image>=0.22,<0.27
  - pyvista>=0.43,<0.50
  - matplotlib>=3.8,<4
  - pooch>=1.8,<2
  - tqdm>=4.66,<5
  - numba>=0.60,<1
  - h5py>=3.10,<4
  - imageio>=2.31,<3
  - rawpy>=0.19,<1
  - jsonschema>=4.18,<5
  - pillow>=10,<14
  - pillow-heif>=0.16,<2
  - av>=12,<19
  - pyamg>=5,<6
  - pygltflib>=1.16,<2
  - zarr>=3.1,<4
  - distributed>=2025.1
  # notebooks extra
  - jupyterlab>=4.0,<5
  - ipykernel>=6.25,<8
  - ipywidgets>=8,<9
  - nbclient>=0.9,<1
  - nbformat>=5.9,<6
  - jupytext>=1.16,<2
  # test extras
  - pytest>=8,<10
  - hypothesis>=6.90,<7
  - nbval>=0.11,<0.12
  - ruff>=0.5
  - mypy>=1.10,<3
  - pytest-xdist>=3.5,<4
  - pip:
      # not packaged on conda-forge under this name (conda's "opencv" lacks the contrib modules)
      - opencv-contrib-python-headless>=4.10,<6
      # pyvista's trame view for notebooks (the conda package lacks the jupyter extra)
      - trame-pyvista[jupyter]>=0.3,<1
      - -e .
