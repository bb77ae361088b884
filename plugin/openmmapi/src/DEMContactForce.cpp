#include "DEMContactForce.h"
#include "internal/DEMContactForceImpl.h"
#include "openmm/OpenMMException.h"
#include "openmm/internal/AssertionUtilities.h"
#include <algorithm>
#include <cmath>
#include <limits>

using namespace VibroOpenMM;
using namespace OpenMM;
using namespace std;

DEMContactForce::DEMContactForce(int numTypes)
    : numTypes(numTypes), normalLaw(HertzKuwabaraKono), tangentialLaw(Coulomb), rollingLaw(RollingNone),
      includeElastic(true), cutoff(1.0) {
    if (numTypes < 1)
        throw OpenMMException("DEMContactForce: numTypes = " + to_string(numTypes) + "; it must be at least 1");
    pairs.resize(numTypes * numTypes, PairInfo{0.0, 0.0, 0.0, 0.0, 0.0, 0.0});
}

void DEMContactForce::checkType(int type, const char* name) const {
    if (type < 0 || type >= numTypes)
        throw OpenMMException(string("DEMContactForce: ") + name + " = " + to_string(type) +
                              " is out of range; types are 0.." + to_string(numTypes - 1) +
                              " (raise numTypes in the constructor)");
}

static void checkParticle(double radius, int role, double nx, double ny) {
    if (!(radius > 0.0))
        throw OpenMMException("DEMContactForce: particle radius = " + to_string(radius) + " mm; it must be > 0");
    if (role != DEMContactForce::Medium && role != DEMContactForce::Boundary)
        throw OpenMMException("DEMContactForce: particle role = " + to_string(role) +
                              "; use DEMContactForce.Medium (0) or DEMContactForce.Boundary (1)");
    if (role == DEMContactForce::Boundary && fabs(sqrt(nx * nx + ny * ny) - 1.0) > 1e-6)
        throw OpenMMException("DEMContactForce: boundary normal (" + to_string(nx) + ", " + to_string(ny) +
                              ") is not a unit vector; normalise it");
}

static const double UnsetArc = std::numeric_limits<double>::quiet_NaN();

int DEMContactForce::addParticle(double radius, int type, int role, int body, int segment, double nx, double ny) {
    checkType(type, "particle type");
    checkParticle(radius, role, nx, ny);
    particles.push_back(ParticleInfo{radius, nx, ny, type, role, body, segment,
                                     {UnsetArc, UnsetArc, UnsetArc, UnsetArc, UnsetArc, UnsetArc, UnsetArc,
                                      UnsetArc, UnsetArc}});
    return (int) particles.size() - 1;
}

void DEMContactForce::getParticleParameters(int index, double& radius, int& type, int& role, int& body,
                                            int& segment, double& nx, double& ny) const {
    ASSERT_VALID_INDEX(index, particles);
    const ParticleInfo& p = particles[index];
    radius = p.radius;
    type = p.type;
    role = p.role;
    body = p.body;
    segment = p.segment;
    nx = p.nx;
    ny = p.ny;
}

void DEMContactForce::setParticleParameters(int index, double radius, int type, int role, int body, int segment,
                                            double nx, double ny) {
    ASSERT_VALID_INDEX(index, particles);
    checkType(type, "particle type");
    checkParticle(radius, role, nx, ny);
    ParticleInfo& p = particles[index];
    p.radius = radius;
    p.nx = nx;
    p.ny = ny;
    p.type = type;
    p.role = role;
    p.body = body;
    p.segment = segment;
}

void DEMContactForce::setBoundaryArc(int index, double curvature, double startT, double startH, double startC,
                                     double startS, double endT, double endH, double endC, double endS) {
    ASSERT_VALID_INDEX(index, particles);
    const double arc[9] = {curvature, startT, startH, startC, startS, endT, endH, endC, endS};
    for (double v : arc)
        if (!std::isfinite(v))
            throw OpenMMException("DEMContactForce: the arc of particle " + to_string(index) +
                                  " has a value that is not finite; give a finite curvature and joint lines");
    if (fabs(sqrt(startC * startC + startS * startS) - 1.0) > 1e-6 || fabs(sqrt(endC * endC + endS * endS) - 1.0) > 1e-6)
        throw OpenMMException("DEMContactForce: the joint tangents of particle " + to_string(index) +
                              " are not unit vectors; normalise them");
    copy(arc, arc + 9, particles[index].arc);
}

void DEMContactForce::getBoundaryArc(int index, double& curvature, double& startT, double& startH, double& startC,
                                     double& startS, double& endT, double& endH, double& endC, double& endS) const {
    ASSERT_VALID_INDEX(index, particles);
    const double* a = particles[index].arc;
    curvature = a[0];
    startT = a[1];
    startH = a[2];
    startC = a[3];
    startS = a[4];
    endT = a[5];
    endH = a[6];
    endC = a[7];
    endS = a[8];
}

void DEMContactForce::setPairParameters(int type1, int type2, double eStar, double damping, double kn, double mu,
                                        double gammaT, double muR) {
    checkType(type1, "type1");
    checkType(type2, "type2");
    PairInfo p{eStar, damping, kn, mu, gammaT, muR};
    pairs[type1 * numTypes + type2] = p;
    pairs[type2 * numTypes + type1] = p;
}

void DEMContactForce::getPairParameters(int type1, int type2, double& eStar, double& damping, double& kn,
                                        double& mu, double& gammaT, double& muR) const {
    checkType(type1, "type1");
    checkType(type2, "type2");
    const PairInfo& p = pairs[type1 * numTypes + type2];
    eStar = p.eStar;
    damping = p.damping;
    kn = p.kn;
    mu = p.mu;
    gammaT = p.gammaT;
    muR = p.muR;
}

void DEMContactForce::setNormalLaw(int law) {
    if (law < Hertz || law > Linear)
        throw OpenMMException("DEMContactForce: normal law = " + to_string(law) +
                              "; use Hertz (0), HertzKuwabaraKono (1), HertzTsuji (2) or Linear (3)");
    normalLaw = law;
}

void DEMContactForce::setTangentialLaw(int law) {
    if (law != TangentialNone && law != Coulomb)
        throw OpenMMException("DEMContactForce: tangential law = " + to_string(law) +
                              "; use TangentialNone (0) or Coulomb (1)");
    tangentialLaw = law;
}

void DEMContactForce::setRollingLaw(int law) {
    if (law != RollingNone && law != RollingConstant)
        throw OpenMMException("DEMContactForce: rolling law = " + to_string(law) +
                              "; use RollingNone (0) or RollingConstant (1)");
    rollingLaw = law;
}

void DEMContactForce::setCutoffDistance(double distance) {
    if (!(distance > 0.0))
        throw OpenMMException("DEMContactForce: cutoff = " + to_string(distance) + " mm; it must be > 0");
    cutoff = distance;
}

void DEMContactForce::setBodyRotates(int body, bool rotates) {
    if (body < 0)
        throw OpenMMException("DEMContactForce: body = " + to_string(body) + "; body ids are >= 0");
    auto it = lower_bound(rotatingBodies.begin(), rotatingBodies.end(), body);
    bool present = (it != rotatingBodies.end() && *it == body);
    if (rotates && !present)
        rotatingBodies.insert(it, body);
    else if (!rotates && present)
        rotatingBodies.erase(it);
}

bool DEMContactForce::getBodyRotates(int body) const {
    return binary_search(rotatingBodies.begin(), rotatingBodies.end(), body);
}

ForceImpl* DEMContactForce::createImpl() const {
    return new DEMContactForceImpl(*this);
}

void DEMContactForce::updateParametersInContext(Context& context) {
    dynamic_cast<DEMContactForceImpl&>(getImplInContext(context)).updateParametersInContext(getContextImpl(context));
}

vector<double> DEMContactForce::getEvents(Context& context) {
    vector<double> events;
    dynamic_cast<DEMContactForceImpl&>(getImplInContext(context)).drainEvents(getContextImpl(context), events);
    return events;
}

vector<double> DEMContactForce::getContactState(Context& context) {
    vector<double> state;
    dynamic_cast<DEMContactForceImpl&>(getImplInContext(context)).getContactState(getContextImpl(context), state);
    return state;
}

void DEMContactForce::setContactState(Context& context, const vector<double>& state) {
    dynamic_cast<DEMContactForceImpl&>(getImplInContext(context)).setContactState(getContextImpl(context), state);
}

vector<double> DEMContactForce::getStepMaxOverlapFractions(Context& context) {
    vector<double> fractions;
    dynamic_cast<DEMContactForceImpl&>(getImplInContext(context)).getStepMaxOverlapFractions(getContextImpl(context),
                                                                                           fractions);
    return fractions;
}
