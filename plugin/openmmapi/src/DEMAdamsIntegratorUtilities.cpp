#include "internal/DEMAdamsIntegratorUtilities.h"
#include "openmm/OpenMMException.h"
#include <algorithm>
#include <cmath>

using namespace VibroOpenMM;
using namespace OpenMM;
using namespace std;

void DEMAdamsIntegratorUtilities::getBodies(const DEMAdamsIntegrator& integrator, vector<DEMAdamsIntegrator::Body>& bodies,
                                            int& numHarmonics, int& numRotations) {
    bodies.clear();
    numHarmonics = numRotations = 0;
    for (int b = 0; b < integrator.getNumBodies(); b++) {
        bodies.push_back(integrator.getBody(b));
        numHarmonics = max(numHarmonics, (int) bodies.back().translation.size());
        numRotations = max(numRotations, (int) bodies.back().rotation.size());
    }
}

void DEMAdamsIntegratorUtilities::computeRamp(double ramp, double t, double& s, double& ds) {
    if (!(ramp > 0)) {
        s = 1.0;
        ds = 0.0;
        return;
    }
    double tau = t / ramp;
    tau = (tau < 0.0 ? 0.0 : (tau > 1.0 ? 1.0 : tau));
    s = tau * tau * tau * (10.0 + tau * (-15.0 + tau * 6.0));
    const double q = tau * (1.0 - tau);
    ds = 30.0 * q * q / ramp;
}

void DEMAdamsIntegratorUtilities::computeRotation(const DEMAdamsIntegrator::Body& body, double ts, double& theta, double& omega) {
    theta = omega = 0.0;
    double s, ds;
    computeRamp(body.ramp, ts, s, ds);
    for (size_t r = 0; r < body.rotation.size(); r++) {
        const DEMAdamsIntegrator::RotationHarmonic& h = body.rotation[r];
        const double sine = h.amplitude * sin(h.omega * ts + h.phase);
        const double term = s * sine - h.theta0;
        const double rate = ds * sine + s * (h.amplitude * h.omega * cos(h.omega * ts + h.phase));
        theta = (r == 0 ? term : theta + term);
        omega = (r == 0 ? rate : omega + rate);
    }
}

int DEMAdamsIntegratorUtilities::getPerDofIndex(const string& name) {
    if (name == "phi")
        return 8;
    if (name.size() == 2 && (name[0] == 'a' || name[0] == 'u') && name[1] >= '0' && name[1] <= '3')
        return (name[0] == 'a' ? 0 : 4) + (name[1] - '0');
    throw OpenMMException("DEMAdamsIntegrator: no per-DOF variable '" + name + "' (use phi, a0..a3, u0..u3)");
}

void DEMAdamsIntegratorUtilities::writeCheckpoint(ostream& stream, long long nstep, double time,
                                                  const vector<double>* const state[NumPerDofArrays]) {
    stream.write((const char*) &nstep, sizeof(nstep));
    stream.write((const char*) &time, sizeof(time));
    for (int k = 0; k < 4; k++) {
        stream.write((const char*) state[k]->data(), sizeof(double) * state[k]->size());
        stream.write((const char*) state[4 + k]->data(), sizeof(double) * state[4 + k]->size());
    }
    stream.write((const char*) state[8]->data(), sizeof(double) * state[8]->size());
}

void DEMAdamsIntegratorUtilities::readCheckpoint(istream& stream, long long& nstep, double& time,
                                                 vector<double>* const state[NumPerDofArrays]) {
    stream.read((char*) &nstep, sizeof(nstep));
    stream.read((char*) &time, sizeof(time));
    for (int k = 0; k < 4; k++) {
        stream.read((char*) state[k]->data(), sizeof(double) * state[k]->size());
        stream.read((char*) state[4 + k]->data(), sizeof(double) * state[4 + k]->size());
    }
    stream.read((char*) state[8]->data(), sizeof(double) * state[8]->size());
    if (!stream)
        throw OpenMMException("DEMAdamsIntegrator: the checkpoint is truncated or of another system");
}
