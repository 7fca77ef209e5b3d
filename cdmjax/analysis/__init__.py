"""Analysis of results: tables and figures (figures.py), SHAP explanations (shap_analysis.py)."""
